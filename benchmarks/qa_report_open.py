"""What a QA report of many panels costs to open in headless Chromium, against the default 24.

The pages are made by the report's own HTML code (dedge_data/qa/report_html.py) from made-up
figures, every tile pointing at one shared PNG, so 10,000 rows cost seconds to write instead of
an hour of rendering; the browser still lays out every panel and runs review.js over all of
them.  Three pages: the default ``--n 24``, ``--rows`` panels as the report writes them (the first
``EAGER_PANELS`` drawn, the rest held as text until scrolled near; tiles ``loading="lazy"``, panels
``content-visibility: auto``), and the same panels all drawn without those three (``eager``),
which shows what they buy.  Each is opened in a fresh tab, ``--rounds`` times in
interleaved order, and the medians are printed with the ratios to the 24-row page:
DOMContentLoaded and first paint (Navigation and Paint Timing, from the start of navigation),
the load event, the JS heap and DOM nodes (DevTools Performance.getMetrics), the resident memory
of all Chromium processes (their RSS summed: shared pages count once per process), and two
interactions timed in the page: showing only undecided panels (the filter) and one exclusion
with the ``x`` key (its save to localStorage included).

    .venv/bin/python -m benchmarks.qa_report_open [--rows 10000] [--rounds 3] [--chromium PATH]
"""

from __future__ import annotations

if not __package__:   # run as a file: the project's packages are not importable that way
    raise SystemExit("run it from the repository root as: python -m benchmarks.qa_report_open")

import argparse
import os
import statistics
import tempfile
from pathlib import Path

import cv2
import numpy as np

from benchmarks.timing import Load
from dedge_data.qa.panel import TILE_TITLES
from dedge_data.qa.report import DEFAULT_SAMPLES, IMAGE_DIR, review_context
from dedge_data.qa.report_html import EAGER_PANELS, overview, page, pending_section, sample_section, samples_by_dataset
from dedge_data.qa.suspicion import SampleFigures
from tests.helpers.devtools import DevTools, evaluate, find_chromium, open_page

TILE_SIZE = (270, 480)            # (h, w): a 960 x 540 SceneFlow frame at the default tile width
EAGER_CSS = ".sample { content-visibility: auto; contain-intrinsic-size: auto 640px; "
FIELDS = ("dcl_ms", "paint_ms", "load_ms", "heap_mb", "nodes", "rss_mb", "filter_ms", "exclude_ms")
TIMING = """(() => {
  const nav = performance.getEntriesByType('navigation')[0];
  const paint = performance.getEntriesByType('paint').find(p => p.name === 'first-contentful-paint');
  const filter = document.getElementById('review-filter');
  let start = performance.now();
  filter.value = 'undecided'; filter.dispatchEvent(new Event('change')); document.body.offsetHeight;
  const filterMs = performance.now() - start;
  filter.value = 'all'; filter.dispatchEvent(new Event('change'));
  start = performance.now();
  document.dispatchEvent(new KeyboardEvent('keydown', {key: 'x', bubbles: true})); document.body.offsetHeight;
  const excludeMs = performance.now() - start;
  localStorage.clear();
  return [nav.domContentLoadedEventEnd, paint ? paint.startTime : NaN, nav.loadEventEnd, filterMs, excludeMs];
})()"""


def fake_figures(rows: int, seed: int = 0) -> list[SampleFigures]:
    """Made-up figures of ``rows`` SceneFlow-like samples, about 5 % flagged, most suspicious first."""
    rng = np.random.default_rng(seed)
    suspicion = np.sort(rng.beta(1, 8, rows))[::-1]
    return [SampleFigures(key=f"sceneflow/flyingthings3d/TRAIN/A/{i // 10:04d}/{i % 10:04d}", dataset="sceneflow",
                          split="train", disparity_source="gt-dense", edge_source="object-index",
                          edge_density=float(rng.uniform(0.02, 0.2)), ignore_share=float(rng.uniform(0, 0.05)),
                          valid_share=1.0, disp_min=float(rng.uniform(0, 5)), disp_max=float(rng.uniform(40, 200)),
                          precision=0.9, recall=0.8, image_support=0.7, support_by_chance=0.3, best_offset=(0, 0),
                          registration_gain=0.0, rule_mismatch=0.0, photometric_error=4.0, photometric_factor=1.0,
                          photometric_gain=0.0, merged_share=0.01, missing_object=0.0,
                          suspicion=float(s), reason="merged instances" if s >= 0.5 else "nothing flagged")
            for i, s in enumerate(suspicion)]


def write_page(folder: Path, rows: int, eager: bool = False) -> Path:
    """An ``index.html`` of ``rows`` panels whose tiles all show ``img/tile.png``."""
    folder.mkdir(parents=True)
    (folder / IMAGE_DIR).mkdir()
    tile = np.random.default_rng(1).integers(0, 256, (*TILE_SIZE, 3), dtype=np.uint8)
    cv2.imwrite(str(folder / IMAGE_DIR / "tile.png"), tile)
    shown = fake_figures(rows)
    tiles = {name: (f"{IMAGE_DIR}/tile.png", TILE_SIZE) for name in TILE_TITLES}
    sections = {"sceneflow": [(sample_section if eager or rank <= EAGER_PANELS else pending_section)(rank, f, tiles)
                              for rank, f in enumerate(shown, 1)]}
    samples, nav = samples_by_dataset(sections, shown)
    text = page(f"benchmark: {rows} rows", f"{rows} made-up samples", overview(shown, {}), samples, "", nav,
                review_context(folder, folder, "0" * 64, None))
    if eager:
        assert EAGER_CSS in text and ' loading="lazy"' in text
        text = text.replace(EAGER_CSS, ".sample { ").replace(' loading="lazy"', "")
    index = folder / "index.html"
    index.write_text(text, encoding="utf-8")
    return index


def tree_rss_mb(root_pid: int) -> float:
    """Summed VmRSS of a process and all its descendants (Linux /proc), MiB."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                parent = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(parent, []).append(int(entry))
    total, todo = 0, [root_pid]
    while todo:
        pid = todo.pop()
        todo += children.get(pid, [])
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            continue
        total += next((int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:")), 0)
    return total / 1024


def open_once(chromium: str, index: Path, profile: Path) -> dict[str, float]:
    """Open ``index`` in a fresh browser; its figures (FIELDS)."""
    browser = DevTools(chromium, profile, deadline_s=300)
    try:
        session = open_page(browser, index.as_uri())
        browser.call("Performance.enable", session=session)
        metrics = {m["name"]: m["value"] for m in browser.call("Performance.getMetrics", session=session)["metrics"]}
        rss = tree_rss_mb(browser.process.pid)
        dcl, paint, load, filter_ms, exclude_ms = evaluate(browser, session, TIMING)
    finally:
        browser.close()
    figures = {"dcl_ms": dcl, "paint_ms": paint, "load_ms": load, "heap_mb": metrics["JSHeapUsedSize"] / 2**20,
               "nodes": metrics["Nodes"], "rss_mb": rss, "filter_ms": filter_ms, "exclude_ms": exclude_ms}
    return {name: float("nan") if value is None else value for name, value in figures.items()}  # no paint: NaN


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog=f"python -m {__spec__.name}", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=10_000, help="panels of the large page (default 10000)")
    parser.add_argument("--rounds", type=int, default=3, help="times each page is opened (median printed)")
    parser.add_argument("--chromium", default=None, help="the Chromium binary (default: found on PATH)")
    args = parser.parse_args(argv)
    chromium = args.chromium or find_chromium()
    if chromium is None:
        parser.error("Chromium not found; install it (apt-get install -y chromium) or pass --chromium")
    load = Load()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        pages = {f"{DEFAULT_SAMPLES} rows": write_page(root / "small", DEFAULT_SAMPLES),
                 f"{args.rows} rows": write_page(root / "large", args.rows),
                 f"{args.rows} rows eager": write_page(root / "eager", args.rows, eager=True)}
        runs: dict[str, list[dict[str, float]]] = {name: [] for name in pages}
        for round_number in range(args.rounds):
            for name, index in pages.items():
                runs[name].append(open_once(chromium, index, root / f"profile-{round_number}-{len(runs[name])}"))
        sizes = {name: index.stat().st_size / 2**20 for name, index in pages.items()}
    medians = {name: {f: statistics.median(r[f] for r in rounds) for f in FIELDS} for name, rounds in runs.items()}
    print(f"{'page':<20} {'html MB':>8} " + " ".join(f"{f:>10}" for f in FIELDS))
    for name, figures in medians.items():
        print(f"{name:<20} {sizes[name]:>8.2f} " + " ".join(f"{figures[f]:>10.1f}" for f in FIELDS))
    small, large, eager = (medians[name] for name in pages)
    for field in ("dcl_ms", "paint_ms", "heap_mb", "rss_mb"):
        print(f"{field}: {args.rows} rows / {DEFAULT_SAMPLES} rows {large[field] / small[field]:.1f} x; "
              f"eager / as written {eager[field] / large[field]:.2f} x")
    print(f"medians of {args.rounds} round(s), pages opened in interleaved order; {load.note()}")


if __name__ == "__main__":
    main()
