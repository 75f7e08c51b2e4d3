"""The edge scores of training.edge_scores as text lines (``dedge metrics --edges``, ``dedge eval``)
and as a chart of the error against the distance to the nearest depth edge (``--plot``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from converters.formats.image import write_image
from training.edge_scores import BIN_OUTLIER_PX, REGION_NAMES
from training.protocols import PIXEL_METRICS

OUTLIER = f">{BIN_OUTLIER_PX:g}px"


def _number(value: Any, unit: str = "") -> str:
    return "-" if value is None else f"{value:.4f}{unit}"


def _headline(summary: dict) -> str:
    """A region's figures as its protocol reports them (one part per protocol under auto)."""
    parts = summary.get("by_protocol", {None: summary})
    cells = []
    for name, part in parts.items():
        figures = {k: v for k, v in part.get("headline", {}).items() if k not in ("average", "region")}
        text = "  ".join(f"{k} {_number(v, '' if k in PIXEL_METRICS else '%')}" for k, v in figures.items())
        cells.append(f"[{name}] {text}" if name else text)
    return "  ".join(cells)


def edge_lines(edges: dict) -> list[str]:
    """The regions, the distance bins and the boundary errors, one table each."""
    lines = [f"edges: from {edges['edges']}; edge band: within {edges['radius']:g} px of a depth edge "
             f"(docs/edge-scores.md)",
             "  region  pixels      as the protocol reports it"]
    for name in REGION_NAMES:
        lines.append(f"  {name:<6}  {edges[name]['pixels']:<10}  {_headline(edges[name])}")
    if "distance_bins" in edges:
        lines.append(f"error by distance to the nearest depth edge (|d - d*| px; {OUTLIER} in %):")
        lines.append(f"  {'px':<6}  {'pixels':<10}  {'EPE':<8}  {OUTLIER}")
        for row in edges["distance_bins"]:
            lines.append(f"  {row['bin']:<6}  {row['pixels']:<10}  {_number(row['EPE']):<8}  "
                         f"{_number(row[OUTLIER], '%')}")
    if "dbe" in edges:
        if edges["dbe_images"] == 0:
            lines.append("depth boundary errors (iBims-1): no edges in the labels")
        else:
            lines.append(f"depth boundary errors (iBims-1, {edges['dbe_images']} image(s) with edges): "
                         f"dbe_acc {edges['dbe_acc']:.4f} px  dbe_comp {edges['dbe_comp']:.4f} px")
    return lines


def draw_bins(edges: dict, title: str = "") -> np.ndarray:
    """RGB chart: one bar per distance bin at its EPE, the pixel count above it."""
    rows = [r for r in edges["distance_bins"]]
    height, width, margin = 360, 640, 56
    canvas = np.full((height, width, 3), 255, np.uint8)
    top = max([r["EPE"] for r in rows if r["EPE"] is not None] + [1e-6]) * 1.2
    x0, x1, y0, y1 = margin, width - 16, 40, height - margin

    def y_of(value: float) -> int:
        return int(round(y1 - value / top * (y1 - y0)))

    font, black = cv2.FONT_HERSHEY_SIMPLEX, (0, 0, 0)
    for tick in np.linspace(0, top, 6):
        cv2.line(canvas, (x0, y_of(tick)), (x1, y_of(tick)), (225, 225, 225), 1)
        cv2.putText(canvas, f"{tick:.2f}", (6, y_of(tick) + 4), font, 0.38, (60, 60, 60), 1, cv2.LINE_AA)
    slot = (x1 - x0) / len(rows)
    for i, row in enumerate(rows):
        left, right = int(x0 + slot * (i + 0.15)), int(x0 + slot * (i + 0.85))
        if row["EPE"] is not None:
            cv2.rectangle(canvas, (left, y_of(row["EPE"])), (right, y1), (200, 110, 70), -1)
            cv2.putText(canvas, f"n={row['pixels']}", (left, y_of(row["EPE"]) - 6), font, 0.35, black, 1,
                        cv2.LINE_AA)
        cv2.putText(canvas, row["bin"], (left, y1 + 18), font, 0.42, black, 1, cv2.LINE_AA)
    cv2.line(canvas, (x0, y1), (x1, y1), black, 1)
    cv2.putText(canvas, "distance to the nearest depth edge (px)", (x0, height - 14), font, 0.42, black, 1,
                cv2.LINE_AA)
    cv2.putText(canvas, title or f"EPE (px) by distance; edges from {edges['edges']}", (x0, 24), font, 0.45,
                black, 1, cv2.LINE_AA)
    return canvas[..., ::-1].copy()   # OpenCV draws BGR; write_image takes RGB


def write_bins_plot(path: str | Path, edges: dict) -> Path:
    """The chart of :func:`draw_bins` as a PNG at ``path``."""
    write_image(Path(path), draw_bins(edges))
    return Path(path)


__all__ = ["draw_bins", "edge_lines", "write_bins_plot"]
