"""The HTML of the QA report: the page, the panels, the ranked overview and the review controls.

:mod:`dedge_data.qa.report` gathers the figures and writes the tiles; this module only turns them
into one self-contained ``index.html``: inline CSS, and one inline script (``static/review.js``)
for the keep / exclude decisions, which works from ``file://`` with no server and never asks the
network for anything.  The decisions a page starts with (``dedge qa --review``) are drawn into the
HTML too, so the page shows them even with scripts off.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping, Sequence
from importlib import resources

from dedge_data import __version__
from dedge_data.qa import colors
from dedge_data.qa.calibration import FLAG_THRESHOLD
from dedge_data.qa.panel import TILE_TITLES
from dedge_data.qa.review import Decision
from dedge_data.qa.suspicion import SampleFigures

SUSPICIOUS = FLAG_THRESHOLD   # panels at or above this suspicion get a red frame
# Panels drawn into the page as HTML; the rest wait as inert text (a <script> of an unknown type,
# which the parser skips over) until scrolled near, so a report of 10,000 panels opens in about
# the time of one of 100 (benchmarks/qa_report_open.py, docs/qa.md "Speed").
EAGER_PANELS = 100
Tiles = dict[str, tuple[str, tuple[int, int]]]   # tile name -> (src, (height, width))


def _static(name: str) -> str:
    """A file of ``dedge_data/qa/static`` (package data), inlined so the page stays one file."""
    return resources.files("dedge_data.qa").joinpath("static", name).read_text(encoding="utf-8")


CSS = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 16px; color: #1b1b1b; background: #fafafa; }
h1 { font-size: 20px; margin: 0 0 4px; } h2 { font-size: 17px; margin: 24px 0 8px; }
h3 { font-size: 14px; margin: 0 0 6px; font-family: ui-monospace, monospace; word-break: break-all; }
nav a { margin-right: 12px; } .meta { color: #555; margin: 0 0 8px; }
.legend span { display: inline-block; margin-right: 14px; }
.swatch { display: inline-block; width: 12px; height: 12px; border: 1px solid #888; vertical-align: -2px;
          margin-right: 4px; }
.sample { background: #fff; border: 1px solid #ddd; border-left: 6px solid #ddd; padding: 8px; margin: 0 0 12px; }
.sample.flag { border-left-color: #d22; }
.figures { font-size: 13px; margin: 0 0 6px; } .figures b { font-weight: 600; }
.figures span { margin-right: 14px; }
.tiles { display: grid; grid-template-columns: repeat(3, minmax(0, 1fr)); gap: 6px; }
figure { margin: 0; } figcaption { font-size: 12px; color: #444; }
img { display: block; width: 100%; height: auto; image-rendering: pixelated; background: #222; }
.charts { display: flex; flex-wrap: wrap; gap: 12px; } .charts img { width: 360px; }
.overview { max-height: 220px; overflow: auto; display: inline-block; border: 1px solid #ddd; background: #fff; }
table.overview-table { border-collapse: collapse; font-size: 13px; }
table.overview-table td, table.overview-table th { padding: 1px 8px; text-align: left; }
table.overview-table tr.flag td { color: #b00; }
table.quality { border-collapse: collapse; font-size: 13px; }
table.quality th, table.quality td { border: 1px solid #ccc; padding: 2px 8px; text-align: right; }
table.quality td.text, table.quality th.text { text-align: left; }
"""


def number(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _percent(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:.1f} %"


def _swatch(colour: colors.RGB, text: str) -> str:
    return f'<span><i class="swatch" style="background: rgb{colour}"></i>{html.escape(text)}</span>'


# What each figure of a sample means, shown as a tooltip where the figure appears (docs/qa.md).
TERMS: dict[str, str] = {
    "suspicion": f"largest calibrated signal score (0-1, same scale for every dataset); {FLAG_THRESHOLD:g} or more "
                 "is flagged, and the reason names the signal",
    "edge density": "edge pixels / labelled (not ignored) pixels",
    "ignored": "pixels with edge value 255 / all pixels",
    "valid disparity": "pixels with valid disparity / all pixels",
    "disparity": "smallest and largest valid disparity",
    "vs disparity jumps": "precision / recall of the depth edges against jumps of the dense disparity (2 px)",
    "image support": "share of edge pixels within 2 px of a Canny edge (chance: the same share for all "
                     "labelled pixels)",
    "best fit": "shift of the whole edge map (up to 8 px) that best fits the image edges, and its relative gain",
    "rule mismatch": "share of edge pixels that differ from the dedge-v1 edges of the stored label maps",
    "photometric": "median |left - right warped by the stored disparity| (grey levels); the factor of the "
                   "disparity that fits best (1: as stored, -1: views swapped) and its gain",
    "objects": "merged: largest share of one instance on a second surface; missing: largest nearer surface "
               "enclosed by one label region, share of the frame",
    "source": "where the disparity and the edges come from",
}


def _term(name: str, titles: bool = True) -> str:
    """A figure's name, with its explanation as a tooltip (``titles=False``: review.js adds it)."""
    title = f' title="{html.escape(TERMS.get(name, name))}"' if titles else ""
    return f"<b{title}>{html.escape(name)}</b>"


def _figure_line(sample: SampleFigures, titles: bool = True) -> str:
    parts = [("suspicion", f"{sample.suspicion:.2f} ({sample.reason})"),
             ("edge density", number(sample.edge_density)),
             ("ignored", _percent(sample.ignore_share)),
             ("valid disparity", _percent(sample.valid_share)),
             ("disparity", "–" if sample.disp_min is None
              else f"{sample.disp_min:.2f} – {sample.disp_max:.2f} px")]
    if sample.precision is not None:
        parts.append(("vs disparity jumps", f"P {sample.precision:.3f} / R {sample.recall:.3f}"))
    if sample.image_support is not None:
        parts.append(("image support", f"{sample.image_support:.3f} (chance {sample.support_by_chance:.3f})"))
        dy, dx = sample.best_offset
        parts.append(("best fit", f"at ({dy:+d}, {dx:+d}) px, gain {sample.registration_gain:.3f}"))
    if sample.rule_mismatch is not None:
        parts.append(("rule mismatch", number(sample.rule_mismatch)))
    if sample.photometric_error is not None:
        parts.append(("photometric", f"error {sample.photometric_error:.1f}, best x{sample.photometric_factor:g}, "
                                     f"gain {sample.photometric_gain:.2f}"))
    if sample.merged_share is not None:
        parts.append(("objects", f"merged {sample.merged_share:.2f}, missing {sample.missing_object:.3f}"))
    parts.append(("source", f"{sample.disparity_source} disparity, {sample.edge_source} edges"))
    return "".join(f"<span>{_term(name, titles)} {html.escape(value)}</span>" for name, value in parts)


def _decision_controls(key: str, decision: Decision | None) -> str:
    """Keep / exclude buttons and the note field of one panel, set to an earlier decision."""
    chosen = decision.decision if decision else "undecided"
    buttons = "".join(
        f'<button type="button" class="decide-{name}" data-decision="{name}" '
        f'aria-pressed="{str(chosen == name).lower()}" title="{hint}">{name}</button>'
        for name, hint in (("keep", "keep this sample (key o)"), ("exclude", "leave this sample out (key x)")))
    note = html.escape(decision.note) if decision else ""
    return (f'<div class="decide">{buttons}<input class="note" type="text" value="{note}" '
            f'placeholder="note (key n)" aria-label="note on {html.escape(key)}"></div>')


def sample_section(rank: int, sample: SampleFigures, tiles: Tiles, decision: Decision | None = None,
                   titles: bool = True) -> str:
    """One panel: key, figures, decision controls and the tiles (loaded when scrolled near);
    ``titles=False`` leaves the tooltips to review.js (``page_terms``), 40 % less text per panel."""
    flag = " flag" if sample.suspicion >= SUSPICIOUS else ""
    chosen = decision.decision if decision else "undecided"
    figures = "".join(
        f'<figure><img src="{html.escape(src)}" width="{w}" height="{h}" loading="lazy" decoding="async" '
        f'alt="{html.escape(TILE_TITLES[name])}">'
        + (f'<figcaption title="{html.escape(TILE_TERMS.get(name, ""))}">' if titles else "<figcaption>")
        + f'{html.escape(TILE_TITLES[name])}</figcaption>'
        "</figure>"
        for name, (src, (h, w)) in tiles.items())
    return (f'<section class="sample{flag}" id="s{rank:03d}" data-key="{html.escape(sample.key)}" '
            f'data-decision="{chosen}"><h3>#{rank} {html.escape(sample.key)}</h3>'
            f'<div class="meta">{html.escape(sample.dataset)} · {html.escape(sample.split)}</div>'
            f'{_decision_controls(sample.key, decision)}'
            f'<div class="figures">{_figure_line(sample, titles)}</div><div class="tiles">{figures}</div></section>')


def pending_section(rank: int, sample: SampleFigures, tiles: Tiles, decision: Decision | None = None) -> str:
    """A panel past EAGER_PANELS: a placeholder of about its height holding the panel's HTML as
    text, swapped in by review.js when scrolled near (or reached with j / k, or a link)."""
    flag = " flag" if sample.suspicion >= SUSPICIOUS else ""
    height, width = next(iter(tiles.values()))[1] if tiles else (1, 1)
    return (f'<div class="pending{flag}" id="s{rank:03d}" data-key="{html.escape(sample.key)}" '
            f'data-decision="{decision.decision if decision else "undecided"}" style="--ratio: {height / width:.4f}">'
            f'<script type="text/x-dedge-panel">{sample_section(rank, sample, tiles, decision, False)}</script></div>')


# What each tile shows, as the tooltip of its caption.
TILE_TERMS: dict[str, str] = {
    "left_edges": "the left image; every depth-edge pixel (edge value 1) painted green",
    "right": "the right image, as stored",
    "disparity": "turbo colours from 0 to the sample's largest valid disparity; black: invalid",
    "semantic": "class colours (the dataset's palette, else a colour per id); white: where the instance id changes",
    "classic": "Canny edges of the left image: texture edges that depth edges must not follow",
    "edge": "the stored edge map: black 0, green 1 (edge), magenta 255 (ignore)",
}


ROW_CHUNK = 500   # overview rows past EAGER_PANELS wait as text in chunks of this many


def overview(shown: Sequence[SampleFigures], decisions: Mapping[str, Decision], eager: int = EAGER_PANELS) -> str:
    """One line per shown sample, linking to its panel: the ranking, and each decision, at a glance.
    Rows past the first ``eager`` wait as text, drawn as the box is scrolled near its end (review.js)."""
    rows = []
    for rank, sample in enumerate(shown, 1):
        decision = decisions.get(sample.key)
        rows.append(f'<tr class="{"flag" if sample.suspicion >= SUSPICIOUS else ""}" '
                    f'data-key="{html.escape(sample.key)}" '
                    f'data-decision="{decision.decision if decision else "undecided"}"><td>{rank}</td>'
                    f'<td><a href="#s{rank:03d}">{html.escape(sample.key)}</a></td>'
                    f"<td>{html.escape(sample.dataset)}</td><td>{sample.suspicion:.2f}</td>"
                    f"<td>{html.escape(sample.reason)}</td><td class='decision'></td></tr>")
    head = (f"<tr><th>#</th><th>sample</th><th>dataset</th><th title=\"{html.escape(TERMS['suspicion'])}\">suspicion"
            "</th><th title=\"the signal behind a flagged suspicion; 'nothing flagged' below the threshold\">"
            "reason</th><th title=\"your keep / exclude decision\">decision</th></tr>")
    waiting = rows[eager:]
    chunks = "".join(f'<script type="text/x-dedge-rows">{"".join(waiting[i:i + ROW_CHUNK])}</script>'
                     for i in range(0, len(waiting), ROW_CHUNK))
    more = f'<p class="more-rows">{len(waiting)} more row(s): scroll on</p>{chunks}' if waiting else ""
    return (f'<div class="overview"><table class="overview-table"><thead>{head}</thead>'
            f'<tbody id="overview-rows">{"".join(rows[:eager])}</tbody></table>{more}</div>')


FILTERS = (("all", "all panels"), ("flagged", "flagged"), ("undecided", "undecided"), ("exclude", "excluded"),
           ("keep", "kept"), ("noted", "with a note"))
KEYS = (("j / k", "next / previous panel"), ("x", "exclude, then next"), ("o", "keep, then next"),
        ("u", "undecided"), ("n", "write a note (Enter or Esc: done)"), ("f", "next filter"),
        ("s", "save the review file"), ("?", "show these keys"))


def _review_bar() -> str:
    """The sticky bar: decision counts, the filter, the reviewer's name, save, and the keys."""
    options = "".join(f'<option value="{value}">{text}</option>' for value, text in FILTERS)
    keys = " · ".join(f"<kbd>{html.escape(key)}</kbd> {html.escape(what)}" for key, what in KEYS)
    return ('<div id="review-bar" class="review-bar"><span id="review-counts">decisions need JavaScript</span>'
            f'<label>show <select id="review-filter">{options}</select></label>'
            '<label>reviewer <input id="review-who" type="text" size="12" placeholder="your name"></label>'
            '<button type="button" id="review-save" title="download the decisions as a review file (key s)">'
            'save review file</button><button type="button" id="review-keys" aria-expanded="false">keys</button>'
            f'<div id="review-help" hidden>{keys}. Decisions are kept in this browser for this report; '
            "save them to a file to use them (docs/qa.md, \"From the report to training\").</div></div>")


def page_terms() -> dict[str, str]:
    """Figure names and tile captions -> their tooltips, for the panels review.js draws."""
    return {**TERMS, **{TILE_TITLES[name]: text for name, text in TILE_TERMS.items() if name in TILE_TITLES}}


def _data_script(review: Mapping[str, object]) -> str:
    """The review context and the tooltips as inline JSON (``<`` escaped: no text ends the script)."""
    text = json.dumps({**review, "terms": page_terms()}, ensure_ascii=False).replace("<", "\\u003c")
    return f'<script type="application/json" id="review-data">{text}</script>'


def page(title: str, summary: str, overview: str, samples: str, datasets: str, nav: str,
         review: Mapping[str, object]) -> str:
    """The whole ``index.html``; ``review``: the report's identity and the decisions it starts with."""
    legend = "".join([_swatch(colors.EDGE_COLOUR, "depth edge"), _swatch(colors.IGNORE_COLOUR, "ignore (255)"),
                      _swatch(colors.INVALID_DISPARITY_COLOUR, "invalid disparity"),
                      _swatch(colors.INSTANCE_BOUNDARY_COLOUR, "instance boundary / Canny edge")])
    legend += (f"</p><p class='legend'><span><b>suspicion</b>: {html.escape(TERMS['suspicion'])}.</span> "
               "<span><b>reason</b>: the signal behind it (docs/qa.md); a red frame marks a flagged sample. "
               "Hover over a figure or a caption for its meaning.</span>")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="generator" content="dedge qa {html.escape(__version__)}">'
            f"<title>{html.escape(title)}</title><style>{CSS}{_static('review.css')}</style></head><body>"
            f"<h1>{html.escape(title)}</h1><p class='meta'>{summary}</p>"
            f"<nav><a href='#samples'>samples</a>{nav}<a href='#datasets'>datasets</a></nav>"
            f"<p class='legend'>{legend}</p>{_review_bar()}{overview}"
            f"<section id='samples'><h2>Samples</h2>{samples}</section>{datasets}"
            f"{_data_script(review)}<script>{_static('review.js')}</script></body></html>\n")


def samples_by_dataset(sections: dict[str, list[str]], figures: Sequence[SampleFigures]) -> tuple[str, str]:
    """(HTML of the panels, navigation links): one sub-section per dataset when the folder mixes
    datasets, each saying how many of its scanned samples are flagged; the plain list otherwise."""
    if len(sections) <= 1:
        return "".join(part for parts in sections.values() for part in parts), ""
    html_parts, links = [], []
    for number, (dataset, parts) in enumerate(sections.items()):
        mine = [f for f in figures if f.dataset == dataset]
        flagged = sum(f.suspicion >= FLAG_THRESHOLD for f in mine)
        anchor = f"dataset-{number:02d}"
        links.append(f"<a href='#{anchor}'>{html.escape(dataset)}</a>")
        html_parts.append(f"<h2 id='{anchor}' class='dataset'>{html.escape(dataset)}: {len(parts)} panel(s); "
                          f"{flagged} of {len(mine)} scanned sample(s) flagged</h2>{''.join(parts)}")
    return "".join(html_parts), "".join(links)


