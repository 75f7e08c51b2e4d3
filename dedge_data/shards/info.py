"""``dedge info``: what a shard folder holds, per dataset and split.

Bytes are the stored (compressed) sizes of each sample's arrays; edge density is the share of
edge pixels among labelled (not ignored, 255) pixels, the figure an edge loss's class balance
depends on. Sample warnings (``schema.WARNING_KINDS``) are counted per kind, with the first
few keys of each, so the frames worth a look can be found without reading the manifest; the
samples an exclusion list kept out at conversion (``dedge convert --exclude``) are counted per list.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dedge_data.schema import EDGE_EDGE, EDGE_IGNORE, WARNING_KINDS
from dedge_data.shards.manifest import ExcludedSample, SampleWarning
from dedge_data.shards.reader import ShardSet

BYTES_PER_MIB = 1 << 20
WARNING_KEYS_SHOWN = 3  # keys listed per warning kind by `dedge info`


@dataclass
class GroupSummary:
    """Totals for one (dataset, split)."""

    dataset: str
    split: str
    samples: int = 0
    shards: set[str] = field(default_factory=set)
    bytes: int = 0
    pixels: int = 0
    edge_pixels: int = 0
    ignored_pixels: int = 0

    @property
    def edge_density(self) -> float | None:
        labelled = self.pixels - self.ignored_pixels
        return self.edge_pixels / labelled if labelled else None

    @property
    def ignored_share(self) -> float | None:
        return self.ignored_pixels / self.pixels if self.pixels else None


@dataclass
class InfoReport:
    folder: Path
    compression: str
    format_version: int
    tool_version: str
    groups: list[GroupSummary]
    skipped: int
    edges_counted: bool
    warnings: list[SampleWarning] = field(default_factory=list)
    excluded: list[ExcludedSample] = field(default_factory=list)


def summarize(folder: str | os.PathLike, *, edges: bool = True, progress: bool = False
              ) -> InfoReport:
    """Count samples, bytes and (unless ``edges=False``) edge pixels per dataset and split."""
    shards = ShardSet(folder)
    groups: dict[tuple[str, str], GroupSummary] = {}
    try:
        for key in tqdm(shards.keys(), unit="sample", desc="info", disable=not progress):
            info = shards.sample_info(key)
            group = groups.setdefault((info["dataset"], info["split"]),
                                      GroupSummary(info["dataset"], info["split"]))
            group.samples += 1
            group.shards.add(info["shard"])
            group.bytes += shards.stored_bytes(key)
            if edges:
                edge = shards.read(key, fields=["edge"])["edge"]
                group.pixels += edge.size
                group.edge_pixels += int(np.count_nonzero(edge == EDGE_EDGE))
                group.ignored_pixels += int(np.count_nonzero(edge == EDGE_IGNORE))
    finally:
        shards.close()
    manifest = shards.manifest
    return InfoReport(folder=shards.root, compression=manifest.compression,
                      format_version=manifest.format_version, tool_version=manifest.tool_version,
                      groups=list(groups.values()), skipped=len(manifest.skipped),
                      edges_counted=edges, warnings=list(manifest.warnings),
                      excluded=list(manifest.excluded))


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.2f}%"


def format_table(report: InfoReport) -> str:
    """The report as an aligned text table with a total row."""
    header = ["dataset", "split", "samples", "shards", "MiB", "MiB/sample", "edge", "ignored"]
    total = GroupSummary("total", "")
    rows = []
    for group in [*report.groups, total]:
        if group is not total:
            total.samples += group.samples
            total.shards |= group.shards
            total.bytes += group.bytes
            total.pixels += group.pixels
            total.edge_pixels += group.edge_pixels
            total.ignored_pixels += group.ignored_pixels
        per_sample = group.bytes / group.samples / BYTES_PER_MIB if group.samples else 0.0
        counted = report.edges_counted
        rows.append([group.dataset, group.split, str(group.samples), str(len(group.shards)),
                     f"{group.bytes / BYTES_PER_MIB:.1f}", f"{per_sample:.2f}",
                     _percent(group.edge_density) if counted else "n/a",
                     _percent(group.ignored_share) if counted else "n/a"])
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    numeric = {2, 3, 4, 5, 6, 7}

    def line(cells: list[str]) -> str:
        return "  ".join(c.rjust(w) if i in numeric else c.ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    lines = [f"{report.folder}: format v{report.format_version}, written by dedge-data "
             f"{report.tool_version}, compression {report.compression}, "
             f"{report.skipped} skipped sample(s)",
             line(header), line(["-" * w for w in widths])]
    lines += [line(row) for row in rows[:-1]]
    lines += [line(["-" * w for w in widths]), line(rows[-1])]
    return "\n".join(lines)


def warning_counts(warnings: Iterable[SampleWarning]) -> dict[str, int]:
    """Warnings per kind, in the order of ``schema.WARNING_KINDS`` (kinds it does not know last)."""
    counts: dict[str, int] = {}
    for warning in warnings:
        counts[warning.kind] = counts.get(warning.kind, 0) + 1
    order = {kind: i for i, kind in enumerate(WARNING_KINDS)}
    return dict(sorted(counts.items(), key=lambda item: (order.get(item[0], len(order)), item[0])))


def warnings_summary(warnings: Iterable[SampleWarning]) -> str:
    """``3 samples (no-valid-ground-truth: 2, grey-left-view: 1)``; a sample with two kinds is
    one sample, counted under each."""
    warnings = list(warnings)
    samples = len({warning.key for warning in warnings})
    kinds = ", ".join(f"{kind}: {count}" for kind, count in warning_counts(warnings).items())
    return f"{samples} sample{'' if samples == 1 else 's'} ({kinds})"


def format_warnings(report: InfoReport) -> str:
    """The report's sample warnings: the summary, then the first keys of each kind ('' if none)."""
    if not report.warnings:
        return ""
    lines = [f"warnings: {warnings_summary(report.warnings)}"]
    for kind in warning_counts(report.warnings):
        keys = [warning.key for warning in report.warnings if warning.kind == kind]
        more = f" (and {len(keys) - WARNING_KEYS_SHOWN} more)" if len(keys) > WARNING_KEYS_SHOWN else ""
        lines.append(f"  {kind}: {', '.join(keys[:WARNING_KEYS_SHOWN])}{more}")
    return "\n".join(lines)


def excluded_counts(excluded: Iterable[ExcludedSample]) -> dict[str, int]:
    """Excluded samples per list, in the order the lists first appear."""
    counts: dict[str, int] = {}
    for sample in excluded:
        counts[sample.list] = counts.get(sample.list, 0) + 1
    return counts


def format_excluded(report: InfoReport) -> str:
    """``excluded at conversion: 3 sample(s) (unused.txt: 2, review.json: 1)``; '' if none."""
    if not report.excluded:
        return ""
    lists = ", ".join(f"{name}: {count}" for name, count in excluded_counts(report.excluded).items())
    return f"excluded at conversion: {len(report.excluded)} sample(s) ({lists})"
