"""The QA report in a real browser: headless Chromium loads it from file://, every image decodes,
nothing is requested from the network, and a screenshot shows the page; then the review loop: two
panels excluded by mouse clicks, one kept from the keyboard, a note typed, the review file
downloaded by the save button and checked, the decisions still there after a reload, and the file
(and the list ``dedge review --to-list`` makes of it) leaving those two samples out of
``dedge convert --exclude``.

Chromium is driven through the DevTools protocol (tests/helpers/devtools.py). Skips (saying why)
without Chromium.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from dedge_data.cli import main
from dedge_data.qa import report as report_module
from dedge_data.qa.report import ReportOptions, write_report
from dedge_data.qa.report_html import TILE_TERMS
from dedge_data.shards.merge import merge
from tests.helpers.devtools import CHROMIUM_CANDIDATES, VIEWPORT, DevTools, evaluate, find_chromium, open_page
from tests.helpers.qa import convert

LOCAL_SCHEMES = ("file:", "about:", "blob:")   # blob: the review file the save button makes in the page
REVIEWER = "qa tester"
NOTE = "edges off the car"


@pytest.fixture(scope="module")
def chromium() -> str:
    path = find_chromium()
    if path is None:
        reason = ("headless Chromium not found (looked for " + ", ".join(CHROMIUM_CANDIDATES)
                  + "); install Debian's package: apt-get install -y chromium")
        print(f"SKIP test_qa_browser: {reason}")
        pytest.skip(reason)
    return path


@pytest.fixture(scope="module")
def report_index(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("browser")
    parts = [convert(root, "sceneflow", "train", 2, 11), convert(root, "cityscapes", "train", 1, 12)]
    merge(root / "merged", parts)
    return write_report(root / "merged", root / "report", ReportOptions(n=3, progress=False)).index


# the tiles load when scrolled near (loading="lazy"): make every image load, then list them
EXPRESSION = ("Promise.all(Array.from(document.images).map(i => { i.loading = 'eager'; "
              "return i.decode().catch(() => null); })).then(() => JSON.stringify(Array.from(document.images).map("
              "i => [i.getAttribute('src'), i.complete, i.naturalWidth, i.naturalHeight])))")


def test_report_loads_offline_in_headless_chromium(chromium, report_index, tmp_path):
    browser = DevTools(chromium, tmp_path / "profile")
    try:
        session = open_page(browser, report_index.as_uri())
        images = json.loads(evaluate(browser, session, EXPRESSION))
        shot = browser.call("Page.captureScreenshot", {"format": "png"}, session)["data"]
    finally:
        browser.close()

    assert len(images) == 3 * 6 + 2 * 2          # 3 panels of 6 tiles, 2 charts for each of 2 datasets
    not_loaded = [src for src, complete, width, height in images if not (complete and width > 0 and height > 0)]
    assert not not_loaded, f"images that did not load: {not_loaded}"
    requests = [event["params"]["request"]["url"] for event in browser.events
                if event.get("method") == "Network.requestWillBeSent"]
    remote = [url for url in requests if not url.startswith(LOCAL_SCHEMES)]
    assert not remote, f"the report asked the network for {remote}"
    report_folder = report_index.parent.as_uri() + "/"
    assert {url for url in requests if url.endswith(".png")} == {report_folder + src for src, *_ in images}
    with Image.open(io.BytesIO(base64.b64decode(shot))) as screenshot:
        pixels = np.asarray(screenshot.convert("RGB"))
    (tmp_path / "screenshot.png").write_bytes(base64.b64decode(shot))
    assert pixels.shape == (VIEWPORT[1], VIEWPORT[0], 3)
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 100    # panels drawn, not a blank page


# --- the review loop ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def review_report(tmp_path_factory) -> dict[str, Path]:
    """Four SceneFlow frames converted, and their report: two panels drawn, two waiting as text
    (report.EAGER_PANELS lowered from 100), so the page's drawing on demand is used too."""
    root = tmp_path_factory.mktemp("review")
    shards = convert(root, "sceneflow", "train", 4, 21)
    report = root / "report"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(report_module, "EAGER_PANELS", 2)
        write_report(shards, report, ReportOptions(n=4, progress=False))
    text = (report / "index.html").read_text(encoding="utf-8")
    assert text.count('type="text/x-dedge-panel"') == 2 and text.count('type="text/x-dedge-rows"') == 1
    return {"raw": root / "raw-sceneflow", "shards": shards, "report": report}


FRAME = "new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))"


def click(browser: DevTools, session: str, selector: str, panel: str | None = None) -> None:
    """A real left click in the middle of the element, scrolled into view first; ``panel``: the id
    of the panel holding it, scrolled to until the page has drawn it."""
    find = f"document.querySelector({json.dumps(selector)})"
    if panel:
        scroll = f"document.getElementById({json.dumps(panel)}).scrollIntoView()"
        evaluate(browser, session, f"(async () => {{ for (let i = 0; i < 50 && !{find}; i++) {{ "
                                   f"{scroll}; await {FRAME}; }} }})()")
    evaluate(browser, session, f"{find}.scrollIntoView({{block: 'center'}}); {FRAME}")
    x, y = evaluate(browser, session, f"(r => [r.x + r.width / 2, r.y + r.height / 2])({find}.getBoundingClientRect())")
    for kind in ("mousePressed", "mouseReleased"):
        browser.call("Input.dispatchMouseEvent", {"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1},
                     session)


def press(browser: DevTools, session: str, key: str) -> None:
    browser.call("Input.dispatchKeyEvent", {"type": "keyDown", "key": key, "text": key if len(key) == 1 else ""},
                 session)
    browser.call("Input.dispatchKeyEvent", {"type": "keyUp", "key": key}, session)


def type_text(browser: DevTools, session: str, text: str) -> None:
    browser.call("Input.insertText", {"text": text}, session)


PANELS = ("JSON.stringify(Array.from(document.querySelectorAll('section.sample')).map("
          "s => [s.dataset.decision, s.querySelector('input.note').value]))")
ROWS = ("(async () => { document.querySelector('.overview').scrollTop = 1e6; await " + FRAME + "; "
        "return Array.from(document.querySelectorAll('#overview-rows tr')).map(r => r.dataset.decision); })()")


def review_in_browser(chromium: str, index: Path, downloads: Path, profile: Path) -> dict[str, Any]:
    """Decide in the page as a person would; returns the counter's text, the panels and overview rows
    after a reload, and the downloaded file."""
    browser = DevTools(chromium, profile)
    try:
        downloads.mkdir()
        browser.call("Browser.setDownloadBehavior", {"behavior": "allowAndName", "downloadPath": str(downloads),
                                                     "eventsEnabled": True})
        session = open_page(browser, index.as_uri())
        click(browser, session, "#review-who")
        type_text(browser, session, REVIEWER)
        press(browser, session, "Escape")
        click(browser, session, '#s001 button[data-decision="exclude"]')
        click(browser, session, '#s003 button[data-decision="exclude"]', "s003")   # drawn when near; now current
        for key in ("k", "o"):               # k: back to panel 2; o: keep it, and on to panel 3
            press(browser, session, key)
        press(browser, session, "n")         # the note of panel 3
        type_text(browser, session, NOTE)
        press(browser, session, "Enter")
        counts = evaluate(browser, session, "document.getElementById('review-counts').textContent")
        since = len(browser.events)
        click(browser, session, "#review-save")
        guid = browser.wait_for("Browser.downloadProgress", since, state="completed")["params"]["guid"]
        since = len(browser.events)
        browser.call("Page.reload", session=session)
        browser.wait_for("Page.loadEventFired", since)
        evaluate(browser, session, f"document.getElementById('s004').scrollIntoView(); {FRAME}")   # drawn when near
        seen = {"counts": counts, "panels": json.loads(evaluate(browser, session, PANELS)),
                "rows": evaluate(browser, session, ROWS), "saved": downloads / guid,
                "tooltip": evaluate(browser, session, "document.querySelector('#s004 figcaption').title")}
    finally:
        browser.close()
    return seen


@pytest.mark.slow
def test_review_clicked_in_chromium_saved_and_left_out_by_convert(chromium, review_report, tmp_path):
    report, shards = review_report["report"], review_report["shards"]
    seen = review_in_browser(chromium, report / "index.html", tmp_path / "downloads", tmp_path / "profile")
    assert seen["counts"].startswith("2 excluded · 1 kept · 1 undecided of 4 panels · kept in this browser")
    assert seen["panels"] == [["exclude", ""], ["keep", ""], ["exclude", NOTE], ["undecided", ""]]
    assert seen["rows"] == ["exclude", "keep", "exclude", "undecided"]      # rows 3 and 4 drawn from text
    assert seen["tooltip"] == TILE_TERMS["left_edges"]                       # added to a drawn panel
    saved = seen["saved"]

    review = json.loads(saved.read_text(encoding="utf-8"))
    keys = json.loads((report / "figures.json").read_text())["shown"]
    manifest = shards / "manifest.json"
    assert {name: review[name] for name in ("format", "version", "report", "shards", "manifest_sha256")} == {
        "format": "dedge-qa-review", "version": 1, "report": str(report.resolve()), "shards": str(shards.resolve()),
        "manifest_sha256": hashlib.sha256(manifest.read_bytes()).hexdigest()}
    assert [(d["key"], d["decision"], d["note"], d["who"]) for d in review["decisions"]] == [
        (keys[0], "exclude", "", REVIEWER), (keys[1], "keep", "", REVIEWER), (keys[2], "exclude", NOTE, REVIEWER)]
    moments = [datetime.fromisoformat(d["when"]) for d in review["decisions"]]
    moments.append(datetime.fromisoformat(review["saved"]))
    assert moments == sorted(moments) and all(m.tzinfo is not None for m in moments)

    runner = CliRunner()
    listed = tmp_path / "excluded.txt"
    result = runner.invoke(main, ["review", str(saved), "--to-list", str(listed)])
    assert result.exit_code == 0, result.output
    lines = listed.read_text(encoding="utf-8").splitlines()
    assert [line for line in lines if not line.startswith("#")] == [keys[0], keys[2]]
    assert f"from the review file {saved}" in lines[0] and f"# {NOTE}" in lines

    out = tmp_path / "shards-without"
    result = runner.invoke(main, ["convert", "sceneflow", str(review_report["raw"]), str(out), "--exclude", str(listed),
                                  "--no-progress"])
    assert result.exit_code == 0, result.output
    written = json.loads((out / "manifest.json").read_text())
    assert sorted(s["key"] for s in written["samples"]) == sorted(set(keys) - {keys[0], keys[2]})
    assert sorted((e["key"], e["list"]) for e in written["excluded"]) == sorted(
        [(keys[0], str(listed)), (keys[2], str(listed))])
