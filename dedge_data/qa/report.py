"""The offline HTML QA report of a shard set: panels of the most suspicious samples first.

Two passes over the shard set:

1. *scan* (progress bar "scoring"): every selected sample (or a seeded subset of ``scan`` of them)
   is read once for its figures (:mod:`dedge_data.qa.suspicion`), the dataset histograms and
   labelgen's edge-quality table;
2. *render* (progress bar "rendering"): the first ``n`` samples in report order get a panel.

The folder written is self-contained: ``index.html`` with inline CSS and the inline script of the
keep / exclude decisions (:mod:`dedge_data.qa.report_html`), the tiles and charts as PNG files
under ``img/`` referenced by relative paths, and ``figures.json`` with the figures of every scanned
sample for scripts.  Nothing refers to the network.  ``ReportOptions.review`` draws the decisions
of an earlier review file (:mod:`dedge_data.qa.review`) into the new page.
"""

from __future__ import annotations

import html
import json
import os
import shutil
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from dedge_data import __version__, catalog
from dedge_data.catalog import DENSE_DISPARITY_SOURCES
from dedge_data.qa import colors
from dedge_data.qa.near_keys import close_keys
from dedge_data.qa.histograms import DisparityHistogram, density_bars, draw_histogram
from dedge_data.qa.panel import DEFAULT_TILE_WIDTH, Panel, render_panel
from dedge_data.qa.calibration import Table, builtin_table, load_table
from dedge_data.qa.suspicion import (
    DEFAULT_TOLERANCE, FIGURE_FIELDS, SORT_KEYS, SampleFigures, edge_radius, label_spec,
    order_samples, sample_figures, score_suspicion,
)
from dedge_data.qa.report_html import (
    EAGER_PANELS, Tiles, number, overview, page, pending_section, sample_section, samples_by_dataset,
)
from dedge_data.qa.review import FORMAT, VERSION, Decision, Review, manifest_sha256, read_review
from dedge_data.qa.scoring import write_suspicion_json
from dedge_data.shards import ShardSet
from dedge_data.shards.exclusions import kept_keys, load_exclusions, manifest_keys
from dedge_data.shards.storage import is_url
from dedge_data.qa.quality_table import QualityRow, QualitySample, edge_quality_table
from labelgen.values import DEFAULT_RADIUS

DEFAULT_SAMPLES = 24
DEFAULT_SCAN = 500            # samples scored per report; larger selections are subsampled (seeded)
PNG_COMPRESSION = 1           # zlib level: twice as fast as 3, files about 6 % larger
INDEX_NAME = "index.html"
FIGURES_NAME = "figures.json"
IMAGE_DIR = "img"
MARKER_NAME = ".dedge-qa-report"   # lets a later run replace an old report, and nothing else
KEY_SUGGESTIONS = 5
PANEL_FIELDS = ("left", "right", "disp", "valid", "edge", "semantic", "instance")
# dataset -> built-in spec, for shards whose provenance names none (the converters' pairing)


class QAError(ValueError):
    """A report or panel cannot be made (bad selection, unknown key, unusable output folder)."""


@dataclass(frozen=True)
class ReportOptions:
    """What to show and how (the options of ``dedge qa``)."""

    n: int = DEFAULT_SAMPLES
    dataset: str | None = None
    split: str | None = None
    sort: str = "suspicion"
    seed: int = 0
    scan: int | None = DEFAULT_SCAN      # None: score every selected sample
    tile_width: int = DEFAULT_TILE_WIDTH
    tolerance: float = DEFAULT_TOLERANCE
    progress: bool = True
    thin_edges: bool = False             # draw depth edges as one-pixel lines
    json_path: Path | None = None        # also write the ranking as ``dedge qa --json`` (scoring.py)
    calibration: Path | None = None      # a calibration table file (default: the built-in one)
    review: Path | None = None           # an earlier review file whose decisions the page starts with
    exclude: tuple[Path, ...] = ()       # exclusion lists whose samples are left out (shards/exclusions.py)

    def table(self) -> Table:
        if self.calibration is None:
            return builtin_table()
        try:
            return load_table(self.calibration)
        except ValueError as err:
            raise QAError(str(err)) from None

    def earlier_review(self) -> Review | None:
        return None if self.review is None else read_review(self.review)

    def check(self) -> None:
        if self.n < 1:
            raise QAError(f"--n must be >= 1, got {self.n}")
        if self.sort not in SORT_KEYS:
            raise QAError(f"unknown sort {self.sort!r}; valid: {', '.join(SORT_KEYS)}")
        if self.scan is not None and self.scan < 1:
            raise QAError(f"--scan must be >= 1, got {self.scan}")
        if self.tile_width < 1:
            raise QAError(f"--tile-width must be >= 1, got {self.tile_width}")


@dataclass
class DatasetStats:
    """Dataset-level counts gathered during the scan."""

    samples: int = 0
    disparity: DisparityHistogram = field(default_factory=DisparityHistogram)
    densities: list[float] = field(default_factory=list)
    disparity_sources: set[str] = field(default_factory=set)


@dataclass
class ReportResult:
    """What a report holds: its index file, shown samples (report order) and scan figures."""

    index: Path
    shown: list[SampleFigures]
    scanned: list[SampleFigures]
    selected: int
    quality: list[QualityRow]
    earlier: Review | None = None          # the review file of ``ReportOptions.review``
    earlier_shown: int = 0                 # its decisions on samples this report shows
    manifest_sha256: str = ""

    def review_warning(self) -> str | None:
        """A line when the earlier review was made on another manifest (decisions match by key)."""
        made_on = self.earlier.manifest_sha256 if self.earlier else None
        if made_on is None or made_on == self.manifest_sha256:
            return None
        return (f"the review file was made on another manifest (sha256 {made_on[:12]}..., this one "
                f"{self.manifest_sha256[:12]}...); its decisions are matched by sample key")


# --- selection ------------------------------------------------------------------------------

def select_keys(shards: ShardSet, dataset: str | None = None, split: str | None = None) -> list[str]:
    """Keys of one dataset and/or split; an empty selection raises QAError naming what exists."""
    keys = shards.keys(split=split, dataset=dataset)
    if keys:
        return keys
    entries = [shards.sample_info(key) for key in shards.keys()]
    if not entries:
        raise QAError(f"{shards.manifest_path}: the shard set holds no samples")
    datasets = sorted({e["dataset"] for e in entries})
    splits = sorted({e["split"] for e in entries if dataset is None or e["dataset"] == dataset})
    raise QAError(f"{shards.manifest_path}: no samples with dataset={dataset or 'any'}, split={split or 'any'}; "
                  f"datasets: {', '.join(datasets)}; splits{f' of {dataset}' if dataset else ''}: "
                  f"{', '.join(splits) or 'none'}")


def check_key(shards: ShardSet, key: str) -> None:
    """Raise QAError for a key the shard set lacks, listing close matches or a few valid keys."""
    if key in shards:
        return
    keys = shards.keys()
    near = close_keys(key, keys, KEY_SUGGESTIONS)
    shown = near or keys[:KEY_SUGGESTIONS]
    what = "close matches" if near else f"e.g. (of {len(keys)})"
    raise QAError(f"{shards.manifest_path}: no sample {key!r}; {what}: {', '.join(shown) or 'none'}")


def scan_keys(keys: Sequence[str], scan: int | None, seed: int) -> list[str]:
    """The samples to score: all, or ``scan`` of them drawn with ``seed`` (kept in manifest order)."""
    if scan is None or len(keys) <= scan:
        return list(keys)
    chosen = np.sort(np.random.default_rng(seed).choice(len(keys), size=scan, replace=False))
    return [keys[i] for i in chosen]


# --- panels ---------------------------------------------------------------------------------

def sample_panel(shards: ShardSet, key: str, tile_width: int = DEFAULT_TILE_WIDTH, thin_edges: bool = False) -> Panel:
    """The panel of one stored sample (``dedge show``); ``thin_edges``: one-pixel edge lines."""
    check_key(shards, key)
    info, attrs = shards.sample_info(key), shards.attrs(key)
    arrays = shards.read(key, [name for name in PANEL_FIELDS if name in info["fields"]])
    spec = label_spec(attrs)
    return render_panel(arrays, key=key, palette=colors.dataset_palette(info["dataset"], spec),
                        radius=edge_radius(attrs), max_width=tile_width, thin_edges=thin_edges)


def save_png(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB uint8 image as PNG, naming the file if OpenCV refuses."""
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), bgr, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION]):
        raise OSError(f"{path}: could not write PNG")


# --- scan -----------------------------------------------------------------------------------

def _scan(shards: ShardSet, keys: Sequence[str], options: ReportOptions, figures: list[SampleFigures],
          stats: dict[str, DatasetStats]) -> Iterator[QualitySample]:
    """Score each sample (appending to ``figures`` and ``stats``) and yield it for the quality table."""
    for key in tqdm(keys, desc="scoring", unit="sample", disable=not options.progress):
        info, attrs = shards.sample_info(key), shards.attrs(key)
        arrays = shards.read(key, [name for name in FIGURE_FIELDS if name in info["fields"]])
        sample = sample_figures(key, info, attrs, arrays, options.tolerance)
        figures.append(sample)
        dataset = stats.setdefault(sample.dataset, DatasetStats())
        dataset.samples += 1
        dataset.disparity.add(arrays["disp"], arrays["valid"])
        dataset.disparity_sources.add(sample.disparity_source)
        if sample.edge_density is not None:
            dataset.densities.append(sample.edge_density)
        if sample.disparity_source not in DENSE_DISPARITY_SOURCES:
            yield QualitySample(sample.dataset, key, disparity_source=sample.disparity_source)
            continue
        yield QualitySample(sample.dataset, key, arrays["left"], arrays["disp"], arrays["valid"].astype(bool),
                            arrays.get("semantic"), arrays.get("instance"),
                            label_spec(attrs) or catalog.label_spec(sample.dataset), sample.disparity_source)


# --- output folder --------------------------------------------------------------------------

def prepare_folder(out: Path) -> Path:
    """A new or empty folder, or an earlier report (whose own files are removed); else QAError."""
    if out.exists() and not out.is_dir():
        raise QAError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not (out / MARKER_NAME).is_file():
            raise QAError(f"{out}: folder is not empty and holds no earlier QA report; "
                          "choose a new or empty folder")
        shutil.rmtree(out / IMAGE_DIR, ignore_errors=True)
        for name in (INDEX_NAME, FIGURES_NAME):
            (out / name).unlink(missing_ok=True)
    (out / IMAGE_DIR).mkdir(parents=True, exist_ok=True)
    (out / MARKER_NAME).write_text(f"written by dedge qa {__version__}\n", encoding="utf-8")
    return out


# --- the dataset section ----------------------------------------------------------------

def _quality_table(rows: Sequence[QualityRow]) -> str:
    head = ("<tr><th class='text'>dataset</th><th class='text'>source</th><th>frames</th><th>precision</th>"
            "<th>recall</th><th>F</th><th class='text'>note</th></tr>")
    body = "".join(
        f"<tr><td class='text'>{html.escape(r.dataset)}</td><td class='text'>{html.escape(r.source)}</td>"
        f"<td>{r.frames}</td><td>{number(r.precision)}</td><td>{number(r.recall)}</td><td>{number(r.f1)}</td>"
        f"<td class='text'>{html.escape(r.note)}</td></tr>" for r in rows)
    return f'<table class="quality">{head}{body}</table>'


def _dataset_section(stats: dict[str, DatasetStats], charts: dict[str, list[tuple[str, str]]],
                     quality: Sequence[QualityRow], tolerance: float) -> str:
    parts = ['<section id="datasets"><h2>Datasets</h2>']
    for name, dataset in stats.items():
        median = number(float(np.median(dataset.densities)) if dataset.densities else None)
        parts.append(f"<h3>{html.escape(name)}</h3><p class='meta'>{dataset.samples} sample(s) scanned · "
                     f"disparity: {html.escape(', '.join(sorted(dataset.disparity_sources)))} · "
                     f"median edge density {median}</p><div class='charts'>")
        parts += [f'<img src="{html.escape(src)}" alt="{html.escape(alt)}">' for src, alt in charts[name]]
        parts.append("</div>")
    parts.append(f"<h2>Label quality: depth vs semantic vs classic edges</h2><p class='meta'>pooled precision / "
                 f"recall / F against disparity edges of dense ground truth (radius {DEFAULT_RADIUS}, tolerance "
                 f"{tolerance:g} px), over the scanned samples</p>{_quality_table(quality)}</section>")
    return "".join(parts)


# --- the report -----------------------------------------------------------------------------

def write_report(shard_path: str | os.PathLike, out: str | os.PathLike,
                 options: ReportOptions = ReportOptions()) -> ReportResult:
    """Write the QA report of the shard set at ``shard_path`` into the folder ``out``."""
    options.check()
    table = options.table()
    earlier = options.earlier_review()
    decisions = {d.key: d for d in earlier.decisions} if earlier else {}
    out = Path(out)
    with ShardSet(shard_path) as shards:
        selected = select_keys(shards, options.dataset, options.split)
        if options.exclude:
            selected = kept_keys(selected, load_exclusions(list(options.exclude)),
                                 manifest_keys(shards.manifest), shard_path)[0]
        prepare_folder(out)
        figures: list[SampleFigures] = []
        stats: dict[str, DatasetStats] = {}
        scanned_keys = scan_keys(selected, options.scan, options.seed)
        scan = _scan(shards, scanned_keys, options, figures, stats)
        quality = edge_quality_table(scan, radius=DEFAULT_RADIUS, tolerance=options.tolerance, progress=False)
        score_suspicion(figures, table)
        shown = order_samples(figures, options.sort, options.seed)[:options.n]
        sections = _render_panels(shards, shown, out, options, decisions)
        sha = manifest_sha256(shards)
    charts = _write_charts(out, stats)
    title = f"Depth-edge QA: {folder_name(shard_path)} ({', '.join(sorted(stats)) or 'no samples'})"
    datasets = _dataset_section(stats, charts, quality, options.tolerance)
    samples, nav = samples_by_dataset(sections, figures)
    review = review_context(shard_path, out, sha, earlier)
    text = page(title, _summary(options, shown, len(selected), len(figures)), overview(shown, decisions, EAGER_PANELS),
                samples, datasets, nav, review)
    index = out / INDEX_NAME
    index.write_text(text, encoding="utf-8")
    (out / FIGURES_NAME).write_text(json.dumps({"sort": options.sort, "shown": [f.key for f in shown],
                                                "samples": [f.to_dict() for f in figures]}, indent=1),
                                    encoding="utf-8")
    if options.json_path is not None:
        write_suspicion_json(options.json_path, figures, shard_path)
    return ReportResult(index=index, shown=shown, scanned=figures, selected=len(selected), quality=quality,
                        earlier=earlier, earlier_shown=sum(f.key in decisions for f in shown),
                        manifest_sha256=sha)


def _render_panels(shards: ShardSet, shown: Sequence[SampleFigures], out: Path, options: ReportOptions,
                   decisions: dict[str, Decision]) -> dict[str, list[str]]:
    """Write the tiles of each shown sample; returns the HTML of its panel, per dataset."""
    sections: dict[str, list[str]] = {}
    rendering = tqdm(shown, desc="rendering", unit="panel", disable=not options.progress)
    for rank, sample in enumerate(rendering, 1):
        panel = sample_panel(shards, sample.key, options.tile_width, options.thin_edges)
        tiles: Tiles = {}
        for name, tile in panel.tiles.items():
            src = f"{IMAGE_DIR}/s{rank:03d}-{name}.png"
            save_png(out / src, tile)
            tiles[name] = (src, tile.shape[:2])
        draw = sample_section if rank <= EAGER_PANELS else pending_section
        section = draw(rank, sample, tiles, decisions.get(sample.key))
        sections.setdefault(sample.dataset, []).append(section)
    return sections


def _summary(options: ReportOptions, shown: Sequence[SampleFigures], selected: int, scanned: int) -> str:
    """The line under the title: what is shown of what, in which order (HTML)."""
    filters = ", ".join(f"{name} {value}" for name, value in (("dataset", options.dataset),
                                                                ("split", options.split)) if value)
    earlier = f"Decisions of {options.review.name} set. " if options.review else ""
    return (f"{len(shown)} of {selected} selected sample(s) shown"
            f"{f' ({html.escape(filters)})' if filters else ''}, sorted by {html.escape(options.sort)}"
            f"{f' (seed {options.seed})' if options.sort == 'random' else ''}; {scanned} scanned"
            f"{f' (seeded subset, seed {options.seed})' if scanned < selected else ''}. "
            f"{'Edges drawn one pixel wide. ' if options.thin_edges else ''}{html.escape(earlier)}"
            f"dedge {html.escape(__version__)}")


def review_context(shard_path: str | os.PathLike, out: Path, sha: str, earlier: Review | None) -> dict:
    """What the page's review file names (report folder, shard folder, manifest sha256) and the
    earlier decisions it starts with, those on samples not shown included (saved again with them)."""
    shards = str(shard_path) if is_url(shard_path) else str(Path(shard_path).resolve())
    return {"format": FORMAT, "version": VERSION, "report": str(out.resolve()), "shards": shards,
            "manifest_sha256": sha, "written_by": f"dedge qa {__version__}",
            "decisions": earlier.to_dict()["decisions"] if earlier else []}


def folder_name(shard_path: str | os.PathLike) -> str:
    """The last part of a shard folder's path or URL (``/data/shards/`` and ``s3://b/shards`` give shards)."""
    return str(shard_path).rstrip("/").rsplit("/", 1)[-1] or str(shard_path)


def _write_charts(out: Path, stats: dict[str, DatasetStats]) -> dict[str, list[tuple[str, str]]]:
    """Disparity and edge-density histograms per dataset; returns (src, alt) per dataset."""
    charts: dict[str, list[tuple[str, str]]] = {}
    for index, (name, dataset) in enumerate(stats.items()):
        counts, edges = dataset.disparity.bars()
        disparity = draw_histogram(counts, edges, title=f"{name}: disparity",
                                   x_label="disparity (px), valid pixels")
        counts, edges = density_bars(dataset.densities)
        density = draw_histogram(counts, edges, title=f"{name}: edge density",
                                 x_label="edge pixels / labelled pixels")
        charts[name] = []
        for kind, image in (("disparity", disparity), ("edge-density", density)):
            src = f"{IMAGE_DIR}/d{index:02d}-{kind}.png"
            save_png(out / src, image)
            charts[name].append((src, f"{name} {kind} histogram"))
    return charts
