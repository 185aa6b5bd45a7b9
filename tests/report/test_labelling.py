"""The labelling page: written from an episode, labelled by key presses in headless Chromium; the saved label.json
validates."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from tea.core.types import LabelSpan
from tea.data import validate as V
from tea.data.a2a import TEMPLATE_LABELS
from tea.data.writer import write_episode
from tea.report.cli import main as report_main
from tea.report.labelling import build_page
from tests.conftest import blank_frames

CHROMIUM = os.environ.get("TEA_CHROMIUM", "/usr/bin/chromium")


@pytest.fixture
def episode(tmp_path):
    frames = blank_frames(24)
    for k, img in frames.items():  # frames that differ, so the screenshot shows the walk
        frames[k] = img.copy()
        frames[k][:, : 20 + 25 * k] = (40, 140, 60)
    ep = write_episode(tmp_path / "mine", "garden_1", "Walk along the bed, turn left, stop at the water butt.", -1,
                       [LabelSpan(0, 999, "[STOP]")], frames=frames)
    (ep / "label.json").write_text(json.dumps(TEMPLATE_LABELS))  # as tea-import leaves it
    return ep


def test_page_is_self_contained(episode, capsys):
    assert report_main(["label", str(episode)]) == 0
    page = (episode / "label.html").read_text()
    assert "http://" not in page and "https://" not in page and "<script src" not in page and "<link" not in page
    data = json.loads(page.split('<script id="data" type="application/json">')[1].split("</script>")[0])
    assert [f["name"] for f in data["frames"]][:3] == ["0'0", "0'2", "0'4"] and len(data["frames"]) == 25
    assert data["segments"] == []  # the template is not offered for editing
    assert "tea-validate" in capsys.readouterr().out


@pytest.mark.slow
def test_label_an_episode_by_key_presses_in_chromium(episode, tmp_path):
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[dev]')")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (CI installs Debian's chromium; apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    page_path = build_page(episode, tmp_path / "label.html")
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                    args=["--no-sandbox", "--disable-background-networking", "--disable-component-update"])
        page = browser.new_page(viewport={"width": 1300, "height": 820}, accept_downloads=True)
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(page_path.resolve().as_uri())
        page.wait_for_selector("body[data-ready='1']")
        kb = page.keyboard
        kb.press("w")  # 0.0 s: WAIT
        for _ in range(3):
            kb.press("ArrowRight")
        kb.press("f")  # 0.6 s: FORWARD
        kb.press("Shift+ArrowRight")  # 1.6 s
        kb.press("l")  # LEFT ROTATE
        kb.press("ArrowRight")
        kb.press("ArrowRight")  # 2.0 s
        kb.press("f")  # FORWARD again
        kb.press("Shift+ArrowRight")
        kb.press("ArrowRight")  # 3.2 s
        kb.press("r")  # a mistake ...
        kb.press("x")  # ... removed
        kb.press("s")  # 3.2 s: STOP
        assert page.locator("#msg").text_content() == "ready to save: 5 segments"
        # the strip under the thumbnails shows each frame's action, in the bar's colours
        tags = page.locator("#strip .tag").evaluate_all("els => els.map((e) => e.className)")
        assert tags[:4] == ["tag a4"] * 3 + ["tag a0"] and tags[-1] == "tag a3"
        # a STOP before the last segment is valid but flagged; X takes it back
        kb.press("Home")
        for _ in range(5):
            kb.press("ArrowRight")  # 1.0 s, inside the first FORWARD
        kb.press("s")
        assert page.locator("#msg").get_attribute("class") == "warn"
        assert "a [STOP] segment at 1.0 s before the last one" in page.locator("#msg").text_content()
        kb.press("x")
        assert page.locator("#msg").text_content() == "ready to save: 5 segments"
        kb.press("End")
        with page.expect_download() as dl:
            page.click("#save")
        saved = tmp_path / "label.json"
        dl.value.save_as(saved)
        png = tmp_path / "labelling_page.png"
        page.screenshot(path=str(png))
        box = page.locator("#bar").bounding_box()  # a click on the bar goes to the frame shown at that time
        page.mouse.click(box["x"] + box["width"] * 0.5, box["y"] + box["height"] / 2)
        assert page.locator("#now").text_content().startswith("t = 2.4 s")
        browser.close()
    assert errors == []
    text = saved.read_text()
    assert text.count("\n") == 7 and text.splitlines()[1] == '  {"time_range": [0, 0.6], "action": "[WAIT]"},'
    labels = json.loads(text)
    assert labels == [{"time_range": [0, 0.6], "action": "[WAIT]"}, {"time_range": [0.6, 1.6], "action": "[FORWARD]"},
                      {"time_range": [1.6, 2], "action": "[LEFT ROTATE]"}, {"time_range": [2, 3.2], "action": "[FORWARD]"},
                      {"time_range": [3.2, 999], "action": "[STOP]"}]
    shutil.copy(saved, episode / "label.json")
    info = json.loads((episode / "info.json").read_text())
    assert not [p for p in V.validate_episode(episode, strict=True) if p.level == V.ERROR]
    assert info["length"] == -1
    assert png.stat().st_size > 20_000
    if os.environ.get("TEA_UPDATE_DOCS"):  # TEA_UPDATE_DOCS=1 refreshes the committed screenshot
        shutil.copy(png, Path(__file__).resolve().parents[2] / "docs" / "labelling_page.png")


@pytest.mark.slow
def test_labels_written_elsewhere_open_for_editing_in_chromium(episode, tmp_path):
    """A valid label.json whose boundaries lie between ticks (0.41 s, as A2A's and hand-written ones do): the page
    opens with it, X on the frame shown at that time removes the boundary and the equal neighbours merge."""
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[dev]')")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (CI installs Debian's chromium; apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    (episode / "label.json").write_text(json.dumps([
        {"time_range": [0, 0.41], "action": "[WAIT]"}, {"time_range": [0.41, 1.63], "action": "[FORWARD]"},
        {"time_range": [1.63, 2.05], "action": "[LEFT ROTATE]"}, {"time_range": [2.05, 3.3], "action": "[FORWARD]"},
        {"time_range": [3.3, 999], "action": "[STOP]"}]))
    page_path = build_page(episode, tmp_path / "label.html")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                    args=["--no-sandbox", "--disable-background-networking", "--disable-component-update"])
        page = browser.new_page(viewport={"width": 1300, "height": 820})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(page_path.resolve().as_uri())
        page.wait_for_selector("body[data-ready='1']")
        rows = lambda: [r.split("\t")[1:] for r in page.locator("#list").inner_text().splitlines()[1:]]  # noqa: E731
        assert rows()[:2] == [["0.0", "0.41", "[WAIT]"], ["0.41", "1.63", "[FORWARD]"]]  # times as written
        edges = page.locator(".cell.edge span").all_inner_texts()
        assert edges == ["0.4", "1.6", "2.0", "3.2"]  # the frames shown when each segment starts
        for _ in range(8):
            page.keyboard.press("ArrowRight")  # 1.6 s: the frame shown at 1.63
        page.keyboard.press("x")
        assert rows() == [["0.0", "0.41", "[WAIT]"], ["0.41", "3.3", "[FORWARD]"], ["3.3", "999", "[STOP]"]]
        browser.close()
    assert errors == []


def test_a_hostile_instruction_cannot_end_or_escape_the_data_script(tmp_path):
    hostile = 'Go on </script><script>alert(1)</script> <!--<script> then stop \u2028 ☘'
    ep = write_episode(tmp_path / "mine", "garden_1", hostile, -1, [LabelSpan(0, 999, "[STOP]")],
                       frames=blank_frames(3))
    page = build_page(ep).read_text(encoding="utf-8")
    body = page.split('<script id="data" type="application/json">')[1]
    data, rest = body.split("</script>", 1)  # the first end tag is the element's own
    assert "<!--" not in data and "</" not in data
    assert json.loads(data)["instruction"] == hostile
