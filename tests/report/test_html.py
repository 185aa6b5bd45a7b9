"""The episode browser: built from a run folder, loaded in headless Chromium (no console errors, one row per
episode, clicking an episode shows its steps)."""

import json
import os
import shutil
from pathlib import Path

import pytest

from tea.report.html import build_report, dataset_root, main

CHROMIUM = os.environ.get("TEA_CHROMIUM", "/usr/bin/chromium")


def test_report_files_and_data(tea_run_dir, synth_split):
    index = build_report(tea_run_dir)
    assert index == tea_run_dir.resolve() / "report" / "index.html"
    page = index.read_text()
    assert "<script src=" not in page.replace('src: "episodes/', "")  # nothing external, no CDN
    assert "http://" not in page and "https://" not in page
    assert dataset_root(tea_run_dir) == synth_split
    rows = json.loads(page.split('<script id="rows" type="application/json">')[1].split("</script>")[0])
    assert sorted(r["id"] for r in rows) == ["farm_1", "village_1"]
    js = (index.parent / "episodes" / "farm_1.js").read_text()
    steps = json.loads(js[js.index(", ") + 2: js.rindex(");")])
    n = len((tea_run_dir / "farm_1" / "steps.jsonl").read_text().splitlines())
    assert len(steps) == n and steps[0]["label"] and steps[0]["right"] in (True, False)
    assert (index.parent / steps[0]["frame"]).is_file()  # a thumbnail copied from the dataset
    with_ev = [s for s in steps if "evidence" in s]
    assert with_ev and (index.parent / with_ev[0]["evidence"]["map"]).resolve().is_file()
    assert list((index.parent / "figures").glob("by_scene.png"))


def test_not_a_run_folder(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2 and "not a run folder" in capsys.readouterr().out


@pytest.mark.slow
def test_browser_in_headless_chromium(tea_run_dir, tmp_path):
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[dev]')")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (CI installs Debian's chromium; apt-get install -y chromium)")
    from tea.report.html import screenshot

    index = build_report(tea_run_dir, figures=False)
    png = tmp_path / "report_browser.png"
    res = screenshot(index, png, chromium=CHROMIUM)
    assert res["errors"] == []
    assert res["rows"] == 2 and res["first"] in ("farm_1", "village_1")
    assert res["steps"] == len((tea_run_dir / res["first"] / "steps.jsonl").read_text().splitlines()) > 0
    assert png.stat().st_size > 20_000
    if os.environ.get("TEA_UPDATE_DOCS"):  # TEA_UPDATE_DOCS=1 refreshes the committed screenshot
        shutil.copy(png, Path(__file__).resolve().parents[2] / "docs" / "report_browser.png")


@pytest.mark.slow
def test_browser_filters_and_sorts(tea_run_dir):
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[dev]')")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (CI installs Debian's chromium; apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    index = build_report(tea_run_dir, figures=False, frames=False)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                    args=["--no-sandbox", "--disable-background-networking", "--disable-component-update"])
        page = browser.new_page()
        page.goto(index.as_uri())
        ids = lambda: page.eval_on_selector_all("tr[data-episode]", "rs => rs.map(r => r.dataset.episode)")  # noqa: E731
        assert ids() == ["farm_1", "village_1"]
        page.select_option("#f-scene", "village")
        assert ids() == ["village_1"]
        page.select_option("#f-scene", "")
        page.click('th[data-key="NE"]')
        ne = page.eval_on_selector_all("tr[data-episode] td:nth-child(7)", "ts => ts.map(t => parseFloat(t.textContent))")
        assert ne == sorted(ne)
        page.click('th[data-key="NE"]')  # again: descending
        ne2 = page.eval_on_selector_all("tr[data-episode] td:nth-child(7)", "ts => ts.map(t => parseFloat(t.textContent))")
        assert ne2 == sorted(ne, reverse=True)
        browser.close()
