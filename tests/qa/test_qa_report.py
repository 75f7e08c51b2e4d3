"""The QA report: panels drawn exactly, figures and suspicion order, HTML that stands on its own.

Shard sets are converted from small synthetic raw trees (96 x 160) through the real converters;
"corrupted" sets are rewritten copies with one sample's labels shifted.
"""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from dedge_data.cli import main
from dedge_data.qa import colors
from dedge_data.qa.histograms import DisparityHistogram, density_bars, draw_histogram
from dedge_data.qa.panel import (
    NO_LABELS_TEXT, TILE_NAMES, overlay_edges, placeholder_tile, render_panel, shrink_disparity,
    shrink_edge_map, shrink_mask,
)
from dedge_data.qa.report import QAError, ReportOptions, sample_panel, write_report
from dedge_data.qa.suspicion import (
    DENSITY_OUTLIER, EMPTY_MAP_OCTAVES, FLAG_THRESHOLD, IGNORE_EXCESS, MERGED_INSTANCES, MISREGISTERED,
    NO_EDGE_LABELS, NO_IMAGE_SUPPORT, NOISE, SampleFigures,
    order_samples, score_suspicion,
)
from dedge_data.schema import EDGE_EDGE, EDGE_IGNORE
from dedge_data.shards import Manifest, ShardSet, ShardWriter
from dedge_data.shards.merge import merge
from dedge_data.synthetic.classes import CITYSCAPES_COLOURS
from labelgen import disparity_edges, edge_quality
from labelgen.cityscapes_labels import CITYSCAPES_LABELS
from dedge_data.qa.quality_sources import shard_samples
from dedge_data.qa.quality_table import edge_quality_table
from tests.helpers.qa import SIZE, convert

SHIFT_PX = 8          # columns a corrupted sample's labels are moved by
QUIET = dict(progress=False)


def rewrite(source: Path, out: Path, changes: dict[str, dict[str, np.ndarray]]) -> Path:
    """A copy of a shard folder in one shard, with some samples' arrays replaced."""
    shards = ShardSet(source)
    out.mkdir(parents=True)
    with ShardWriter(out / "corrupted-00000.h5", compression="gzip") as writer:
        for key in shards.keys():
            writer.add(key, {**shards.read(key), **changes.get(key, {})}, shards.attrs(key))
    shards.close()
    Manifest.from_records([writer.record], command={"test": "corrupted"}, compression="gzip").save(out)
    return out


def shifted(array: np.ndarray, fill: int) -> np.ndarray:
    """``array`` moved SHIFT_PX columns to the right (the labels of a misregistered annotation)."""
    out = np.full_like(array, fill)
    out[:, SHIFT_PX:] = array[:, :-SHIFT_PX]
    return out


@pytest.fixture(scope="module")
def sets(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("qa")
    parts = {"sceneflow": convert(root, "sceneflow", "train", 4, 1),
             "cityscapes": convert(root, "cityscapes", "train", 3, 2),
             "kitti2015": convert(root, "kitti2015", "training", 2, 3),
             "kitti2012": convert(root, "kitti2012", "training", 1, 4)}
    merge(root / "merged", [parts[name] for name in ("sceneflow", "cityscapes", "kitti2015", "kitti2012")])
    parts["merged"] = root / "merged"
    return parts


@pytest.fixture(scope="module")
def corrupted(sets, tmp_path_factory) -> dict[str, tuple[Path, str]]:
    """SceneFlow with one shifted edge map; Cityscapes with one sample's labels *and* edges shifted."""
    root = tmp_path_factory.mktemp("corrupted")
    with ShardSet(sets["sceneflow"]) as shards:
        sf_key = shards.keys()[1]
        sf_edge = shifted(shards.read(sf_key, ["edge"])["edge"], 0)
    with ShardSet(sets["cityscapes"]) as shards:
        cs_key = shards.keys()[2]
        arrays = shards.read(cs_key, ["edge", "semantic", "instance"])
    cs_change = {"edge": shifted(arrays["edge"], EDGE_IGNORE), "semantic": shifted(arrays["semantic"], 0),
                 "instance": shifted(arrays["instance"], 0)}
    return {"sceneflow": (rewrite(sets["sceneflow"], root / "sf", {sf_key: {"edge": sf_edge}}), sf_key),
            "cityscapes": (rewrite(sets["cityscapes"], root / "cs", {cs_key: cs_change}), cs_key)}


@pytest.fixture(scope="module")
def report(sets, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "qa"
    return write_report(sets["merged"], out, ReportOptions(n=6, **QUIET))


class _Page(HTMLParser):
    """Collects tags, image sources with their size attributes, links and scripts of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.images: list[dict[str, str]] = []
        self.links: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        values = {name: value or "" for name, value in attrs}
        if tag == "img":
            self.images.append(values)
        for name in ("href", "src"):
            if name in values:
                self.links.append(values[name])


def parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    return page


def read_png(path: Path) -> np.ndarray:
    with Image.open(path) as image:
        image.load()
        assert image.mode == "RGB", f"{path}: mode {image.mode}"
        return np.asarray(image)


def edge_pixels_of(image: np.ndarray) -> np.ndarray:
    return np.all(image == np.array(colors.EDGE_COLOUR, np.uint8), axis=-1)


def block_any(mask: np.ndarray, factor: int) -> np.ndarray:
    height, width = mask.shape
    return mask.reshape(height // factor, factor, width // factor, factor).any(axis=(1, 3))


# --- drawing ----------------------------------------------------------------------------------

def test_overlay_has_the_edge_colour_exactly_where_edge_is_one(sets):
    with ShardSet(sets["cityscapes"]) as shards:
        arrays = shards.read(shards.keys()[0], ["left", "edge"])
    left, edge = arrays["left"].copy(), arrays["edge"]
    assert (edge == EDGE_EDGE).any() and (edge == EDGE_IGNORE).any()
    # Image pixels that already have the edge colour, on and off edges, must not read as edges.
    left[::7, ::5] = colors.EDGE_COLOUR
    out = overlay_edges(left, edge == EDGE_EDGE)
    assert np.array_equal(edge_pixels_of(out), edge == EDGE_EDGE)
    off = edge != EDGE_EDGE
    changed = np.any(out != left, axis=-1) & off
    assert np.array_equal(changed, off & edge_pixels_of(left))          # only coincident pixels move...
    assert np.abs(out.astype(int) - left.astype(int))[changed].max() == 1  # ...by one grey level


def test_report_overlay_png_matches_edges_at_full_and_half_scale(sets, tmp_path):
    full = write_report(sets["sceneflow"], tmp_path / "full", ReportOptions(n=2, **QUIET))
    half = write_report(sets["sceneflow"], tmp_path / "half", ReportOptions(n=2, tile_width=SIZE[1] // 2, **QUIET))
    with ShardSet(sets["sceneflow"]) as shards:
        for result, factor in ((full, 1), (half, 2)):
            for rank, sample in enumerate(result.shown, 1):
                edge = shards.read(sample.key, ["edge"])["edge"]
                saved = read_png(result.index.parent / "img" / f"s{rank:03d}-left_edges.png")
                assert saved.shape == (SIZE[0] // factor, SIZE[1] // factor, 3)
                assert np.array_equal(edge_pixels_of(saved), block_any(edge == EDGE_EDGE, factor))


def test_shrinking_keeps_thin_structures_and_valid_means():
    mask = np.zeros((8, 8), bool)
    mask[3, 5] = True
    assert np.array_equal(np.argwhere(shrink_mask(mask, (4, 4))), [[1, 2]])
    edge = np.zeros((4, 4), np.uint8)
    edge[0, 0], edge[0, 1], edge[3, 3] = EDGE_IGNORE, EDGE_EDGE, EDGE_IGNORE
    assert shrink_edge_map(edge, (2, 2)).tolist() == [[EDGE_EDGE, 0], [0, EDGE_IGNORE]]
    disp = np.array([[4, 8, 0, 0], [0, 0, 0, 0]], np.float32)
    mean, valid = shrink_disparity(disp, disp > 0, (1, 2))
    assert mean.tolist() == [[6.0, 0.0]] and valid.tolist() == [[True, False]]


def test_panel_tiles_use_the_exact_colours(sets):
    with ShardSet(sets["cityscapes"]) as shards:
        arrays = shards.read(shards.keys()[0])
    panel = render_panel(arrays, palette=colors.dataset_palette("cityscapes"))
    assert list(panel.tiles) == list(TILE_NAMES) and panel.scale == 1.0
    edge, valid = arrays["edge"], arrays["valid"].astype(bool)
    expected_edge = np.zeros(edge.shape + (3,), np.uint8)
    expected_edge[edge == EDGE_EDGE] = colors.EDGE_COLOUR
    expected_edge[edge == EDGE_IGNORE] = colors.IGNORE_COLOUR
    assert np.array_equal(panel.tiles["edge"], expected_edge)
    invalid_colour = np.all(panel.tiles["disparity"] == colors.INVALID_DISPARITY_COLOUR, axis=-1)
    assert not valid.all() and np.array_equal(invalid_colour, ~valid)
    semantic = panel.tiles["semantic"]
    boundary = np.all(semantic == colors.INSTANCE_BOUNDARY_COLOUR, axis=-1)
    assert boundary.any()
    assert np.array_equal(semantic[~boundary], colors.CITYSCAPES_PALETTE[arrays["semantic"]][~boundary])


def test_each_dataset_gets_its_own_class_colours():
    from converters.formats.vkitti2 import CLASS_IDS, COLOURS

    assert np.array_equal(colors.dataset_palette("cityscapes"), colors.CITYSCAPES_PALETTE)
    assert np.array_equal(colors.dataset_palette("kitti2015"), colors.CITYSCAPES_PALETTE)
    vkitti2 = colors.dataset_palette("vkitti2")
    assert [tuple(vkitti2[CLASS_IDS[name]]) for name in ("Car", "Road", "Sky")] == [
        COLOURS["Car"], COLOURS["Road"], COLOURS["Sky"]]
    assert colors.dataset_palette("sceneflow") is None and colors.dataset_palette("tartanair") is None
    assert np.array_equal(colors.dataset_palette("my-dataset", spec="cityscapes"), colors.CITYSCAPES_PALETTE)


def test_cityscapes_palette_is_the_label_table():
    ids = [label.id for label in CITYSCAPES_LABELS]
    assert ids == list(range(34)) and len(set(ids)) == len(ids)
    assert {label.id: label.colour for label in CITYSCAPES_LABELS} == CITYSCAPES_COLOURS
    assert [label.id for label in CITYSCAPES_LABELS if label.has_instances] == list(range(24, 34))
    assert colors.class_colours(np.array([[26, 99]], np.uint8)).tolist() == [[[0, 0, 142],
                                                                             list(colors.UNKNOWN_CLASS_COLOUR)]]
    assert not np.all(colors.DISPARITY_LUT == colors.INVALID_DISPARITY_COLOUR, axis=-1).any()


def test_panel_without_labels_and_composition(sets, tmp_path):
    with ShardSet(sets["kitti2012"]) as shards:
        key = shards.keys()[0]
        panel = sample_panel(shards, key)
    assert np.all(panel.tiles["edge"] == colors.IGNORE_COLOUR)   # edge source "none": all ignored
    assert np.array_equal(panel.tiles["semantic"], placeholder_tile(SIZE, NO_LABELS_TEXT))
    out = tmp_path / "panel.png"
    result = CliRunner().invoke(main, ["show", str(sets["kitti2012"]), key, "-o", str(out), "--tile-width", "80"])
    assert result.exit_code == 0, result.output
    with ShardSet(sets["kitti2012"]) as shards:
        small = sample_panel(shards, key, tile_width=80)
    composed = read_png(out)
    assert np.array_equal(composed, small.compose(title=key))
    for name, tile in small.tiles.items():
        y, x, h, w = small.tile_box(name, titled=True)
        assert np.array_equal(composed[y:y + h, x:x + w], tile)


# --- figures and order ------------------------------------------------------------------------

def test_figures_are_the_samples_own_numbers(report, sets):
    by_key = {f.key: f for f in report.scanned}
    with ShardSet(sets["merged"]) as shards:
        assert sorted(by_key) == sorted(shards.keys())
        for key in shards.keys():
            arrays, figures = shards.read(key), by_key[key]
            edge, valid, disp = arrays["edge"], arrays["valid"].astype(bool), arrays["disp"]
            labelled = int((edge != EDGE_IGNORE).sum())
            assert figures.valid_share == valid.mean()
            assert figures.ignore_share == (edge == EDGE_IGNORE).mean()
            assert figures.edge_density == ((edge == EDGE_EDGE).sum() / labelled if labelled else None)
            assert (figures.disp_min, figures.disp_max) == (float(disp[valid].min()), float(disp[valid].max()))
            if figures.dataset == "sceneflow":     # dense ground truth: P / R against disparity jumps
                quality = edge_quality(edge, disparity_edges(disp, valid, radius=2), tolerance=2)
                assert (figures.precision, figures.recall) == (quality.precision, quality.recall)
                assert figures.rule_mismatch == 0.0
            else:
                assert figures.precision is None and figures.recall is None
    with ShardSet(sets["kitti2012"]) as shards:
        assert by_key[shards.keys()[0]].reason == NO_EDGE_LABELS and by_key[shards.keys()[0]].suspicion == 0


def test_suspicion_puts_a_shifted_edge_map_first(corrupted):
    folder, bad_key = corrupted["sceneflow"]
    result = write_report(folder, folder.parent / "report-sf", ReportOptions(n=4, **QUIET))
    assert [f.key for f in result.shown][0] == bad_key
    by_key = {f.key: f for f in result.scanned}
    assert by_key[bad_key].precision == min(f.precision for f in result.scanned)
    assert by_key[bad_key].rule_mismatch > 0.5
    assert [f.suspicion for f in result.shown] == sorted((f.suspicion for f in result.scanned), reverse=True)
    for sample in result.scanned:
        assert sample.signals[NOISE] == 1 - sample.precision
        assert sample.suspicion == max(sample.scores.values())


def test_sparse_data_flags_labels_that_fit_the_image_better_elsewhere(corrupted):
    """Cityscapes (SGM disparity): labels and edges moved together still disagree with the image."""
    folder, bad_key = corrupted["cityscapes"]
    result = write_report(folder, folder.parent / "report-cs", ReportOptions(n=3, **QUIET))
    first = result.shown[0]
    # Moved labels also lay instances over two surfaces, which scores higher; misregistered ranks it first too.
    assert first.key == bad_key and first.reason in (MISREGISTERED, MERGED_INSTANCES)
    assert first.suspicion >= FLAG_THRESHOLD
    assert first.scores[MISREGISTERED] == max(f.scores[MISREGISTERED] for f in result.scanned)
    assert first.rule_mismatch == 0.0 and first.precision is None
    assert first.best_offset[1] == -SHIFT_PX        # moving the labels back fits the image best
    assert all(abs(f.best_offset[1]) <= 2 for f in result.scanned if f.key != bad_key)


def _figures(key: str, density: float | None, dataset: str = "d") -> SampleFigures:
    return SampleFigures(key, dataset, "train", "sgm", "depth", density, 0.0, 1.0, 0.0, 1.0)


def test_edge_density_and_random_orders():
    figures = [_figures("a", 0.2), _figures("b", None), _figures("c", 0.4), _figures("d", 0.2)]
    assert [f.key for f in order_samples(figures, "edge-density")] == ["c", "a", "d", "b"]
    permutation = np.random.default_rng(7).permutation(4)
    assert [f.key for f in order_samples(figures, "random", seed=7)] == [figures[i].key for i in permutation]
    with pytest.raises(ValueError, match="unknown sort 'size'.*suspicion, edge-density, random"):
        order_samples(figures, "size")


def test_density_outlier_against_the_dataset_median():
    figures = [_figures("a", 0.1), _figures("b", 0.1), _figures("c", 0.1), _figures("d", 0.2), _figures("e", 0.0),
               _figures("x", 0.8, dataset="other")]
    score_suspicion(figures)
    signals = {f.key: f.signals.get(DENSITY_OUTLIER) for f in figures}   # octaves from the dataset's median
    assert signals == {"a": 0.0, "b": 0.0, "c": 0.0, "d": 1.0, "e": EMPTY_MAP_OCTAVES, "x": None}
    assert [f.key for f in order_samples(figures, "suspicion")][:2] == ["e", "d"]


def test_report_order_on_the_real_report_follows_the_sort(sets, tmp_path):
    dense = write_report(sets["merged"], tmp_path / "density", ReportOptions(n=20, sort="edge-density", **QUIET))
    densities = [f.edge_density for f in dense.shown]
    assert densities[-1] is None and densities[:-1] == sorted(densities[:-1], reverse=True)
    options = ReportOptions(n=20, sort="random", seed=3, **QUIET)
    shuffled = write_report(sets["merged"], tmp_path / "random", options)
    permutation = np.random.default_rng(3).permutation(len(shuffled.scanned))
    assert [f.key for f in shuffled.shown] == [shuffled.scanned[i].key for i in permutation]


# --- the HTML report --------------------------------------------------------------------------

def test_html_parses_and_every_image_exists_and_decodes(report):
    page = parse(report.index)
    folder = report.index.parent
    assert "link" not in page.tags and "iframe" not in page.tags
    # the two inline scripts of the review controls (their data, review.js): nothing loaded from elsewhere
    assert page.tags.count("script") == 2 and not any(link.endswith(".js") for link in page.links)
    assert len(report.shown) == 6 and page.tags.count("section") == 6 + 1 + 1   # samples, #samples, #datasets
    assert len(page.images) == 6 * len(TILE_NAMES) + 2 * 4                       # tiles + 2 charts per dataset
    for link in page.links:
        parsed = urlparse(link)
        if link.startswith("#"):
            continue
        assert not parsed.scheme and not parsed.netloc and not link.startswith("/") and ".." not in link, link
    for image in page.images:
        path = folder / image["src"]
        assert path.is_file(), image["src"]
        decoded = read_png(path)
        if "width" in image:
            assert decoded.shape[:2] == (int(image["height"]), int(image["width"]))
    text = report.index.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text and "url(" not in text
    shown = json.loads((folder / "figures.json").read_text())
    assert shown["shown"] == [f.key for f in report.shown] and len(shown["samples"]) == 8 + 2


def test_quality_table_is_labelgens_table_of_the_scanned_samples(report, sets):
    expected = edge_quality_table(shard_samples(sets["merged"]), radius=2, tolerance=2)
    assert [row.to_dict() for row in report.quality] == [row.to_dict() for row in expected]
    text = report.index.read_text(encoding="utf-8")
    assert [row.source for row in report.quality if row.dataset == "sceneflow"] == ["depth", "semantic", "classic"]
    depth = next(row for row in report.quality if row.dataset == "sceneflow" and row.source == "depth")
    assert f"<td>{depth.precision:.3f}</td><td>{depth.recall:.3f}</td>" in text
    assert "no dense ground-truth disparity" in text


def test_histograms_count_and_draw():
    histogram = DisparityHistogram()
    histogram.add(np.array([[0.5, 1.2, 1.9, 7.0]], np.float32), np.array([[1, 1, 1, 0]], bool))
    histogram.add(np.array([[3.5]], np.float32), np.array([[1]], bool))
    assert histogram.counts.tolist() == [1, 2, 0, 1] and histogram.total == 4
    counts, edges = histogram.bars(max_bars=2)
    assert counts.tolist() == [3, 1] and edges.tolist() == [0.0, 2.0, 4.0]
    counts, edges = density_bars([0.12, None, 0.02], bins=3)
    assert counts.tolist() == [1, 0, 1] and edges[-1] == pytest.approx(0.15)
    chart = draw_histogram(np.array([3, 1]), np.array([0.0, 2.0, 4.0]), title="t", x_label="x", size=(120, 200))
    bar = np.all(chart == (70, 110, 180), axis=-1)
    columns = np.flatnonzero(bar.any(axis=0))
    assert chart.shape == (120, 200, 3) and bar.sum(axis=0).max() == 120 - 24 - 34   # tallest bar: full plot
    assert columns.min() == 52 + 1 and columns.max() == 200 - 12 - 2 and len(columns) == 200 - 12 - 53 - 2
    empty = draw_histogram(np.zeros(0, int), np.zeros(1), title="t", x_label="x")
    assert not np.all(empty == (70, 110, 180), axis=-1).any()


# --- command line and errors ------------------------------------------------------------------

def test_cli_qa_writes_a_report_and_can_rewrite_it(sets, tmp_path):
    out = tmp_path / "cli-report"
    args = ["qa", str(sets["merged"]), "--report", str(out), "--n", "2", "--dataset", "cityscapes",
            "--no-progress"]
    for _ in range(2):     # the second run replaces the first report
        result = CliRunner().invoke(main, args)
        assert result.exit_code == 0, result.output
        assert f"{out / 'index.html'}: 2 panel(s) of 3 selected sample(s), 3 scanned" in result.output
    assert sorted(p.name for p in (out / "img").iterdir() if p.name.startswith("s")) == sorted(
        f"s{rank:03d}-{name}.png" for rank in (1, 2) for name in TILE_NAMES)


def test_cli_errors_name_the_problem(sets, tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, ["show", str(sets["merged"]), "cityscapes/train/nowhere",
                                  "-o", str(tmp_path / "p.png")])
    assert result.exit_code == 1
    assert "no sample 'cityscapes/train/nowhere'" in result.output and "cityscapes/train/" in result.output
    result = runner.invoke(main, ["qa", str(sets["merged"]), "--report", str(tmp_path / "r"), "--dataset", "kitti",
                                  "--no-progress"])
    assert result.exit_code == 1
    assert "no samples with dataset=kitti" in result.output
    assert "datasets: cityscapes, kitti2012, kitti2015, sceneflow" in result.output
    result = runner.invoke(main, ["qa", str(sets["merged"]), "--report", str(tmp_path / "r2"), "--split", "val",
                                  "--no-progress"])
    assert result.exit_code == 1 and "splits: train, training" in result.output
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    result = runner.invoke(main, ["qa", str(sets["merged"]), "--report", str(busy), "--no-progress"])
    assert result.exit_code == 1 and "not empty and holds no earlier QA report" in result.output
    assert (busy / "notes.txt").read_text() == "mine"
    result = runner.invoke(main, ["show", str(sets["merged"]), "x", "-o", str(tmp_path / "p.jpg")])
    assert result.exit_code == 2 and "name the file *.png" in result.output
    with pytest.raises(QAError, match="--n must be >= 1"):
        write_report(sets["merged"], tmp_path / "r3", ReportOptions(n=0))


def test_image_support_signals_are_chance_corrected():
    def sample(key: str, support: float, chance: float, ignore: float) -> SampleFigures:
        figures = _figures(key, 0.1)
        figures.image_support, figures.support_by_chance, figures.ignore_share = support, chance, ignore
        figures.registration_gain, figures.best_offset = 0.0, (0, 0)
        return figures

    figures = [sample("random", 0.4, 0.4, 0.1), sample("weak", 0.49, 0.4, 0.1), sample("good", 0.9, 0.4, 0.3)]
    score_suspicion(figures)
    by_key = {f.key: f.signals for f in figures}
    assert by_key["random"][NO_IMAGE_SUPPORT] == 1.0                      # 1 - kappa: no better than chance
    assert by_key["weak"][NO_IMAGE_SUPPORT] == pytest.approx(1 - (0.49 - 0.4) / 0.6)   # 0.85
    assert by_key["good"][NO_IMAGE_SUPPORT] == pytest.approx(1 - (0.9 - 0.4) / 0.6)
    assert by_key["good"][IGNORE_EXCESS] == pytest.approx(0.2) and by_key["random"][IGNORE_EXCESS] == 0.0
    ranked = sorted(figures, key=lambda f: -f.scores[NO_IMAGE_SUPPORT])
    assert [f.key for f in ranked] == ["random", "weak", "good"]
    good = next(f for f in figures if f.key == "good")     # 20 % more ignored than the median: flagged for it
    assert good.reason == IGNORE_EXCESS and good.suspicion >= FLAG_THRESHOLD
