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
    assert main([str(tmp_path)]) == 2 and "not a run folder" in capsys.readouterr().err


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


def _chromium():
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[dev]')")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (CI installs Debian's chromium; apt-get install -y chromium)")


ODD = "farm_1 #50%?&x"  # characters a URL path must encode


def _odd_copy(tea_run_dir, tmp_path):
    run = tmp_path / "odd run #1"
    shutil.copytree(tea_run_dir, run, ignore=shutil.ignore_patterns("report", "figures", "case_study.png"))
    (run / "farm_1").rename(run / ODD)
    return run


def test_paths_are_percent_encoded(tea_run_dir, tmp_path):
    from urllib.parse import unquote

    run = _odd_copy(tea_run_dir, tmp_path)
    index = build_report(run, figures=False)
    js = (index.parent / "episodes" / f"{ODD}.js").read_text()
    steps = json.loads(js[js.index(", ") + 2: js.rindex(");")])
    urls = [u for s in steps if "evidence" in s for u in (s["evidence"]["image"], s["evidence"]["map"])]
    assert urls and all("#" not in u and " " not in u and "?" not in u for u in urls)
    assert "%2350%25%3F%26x" in urls[0]
    assert all((index.parent / unquote(u)).is_file() for u in urls)  # each URL names a file that is there


@pytest.mark.slow
def test_odd_folder_names_still_load_their_images(tea_run_dir, tmp_path):
    _chromium()
    from playwright.sync_api import sync_playwright

    run = _odd_copy(tea_run_dir, tmp_path)
    index = build_report(run, figures=False)
    rows = json.loads(index.read_text().split('<script id="rows" type="application/json">')[1].split("</script>")[0])
    assert ODD in {r["key"] for r in rows}
    js = (index.parent / "episodes" / f"{ODD}.js").read_text()
    with_ev = [i for i, s in enumerate(json.loads(js[js.index(", ") + 2: js.rindex(");")])) if "evidence" in s]
    errors = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                    args=["--no-sandbox", "--disable-background-networking", "--disable-component-update"])
        page = browser.new_page()
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.goto(index.as_uri())
        page.locator('tr[data-episode="farm_1"]').click()  # its id; its folder is ODD
        page.wait_for_selector('#episode[data-loaded="farm_1"]')
        page.locator("#steps .step[data-tick]").nth(with_ev[0]).click()
        page.wait_for_function("() => document.querySelectorAll('#detail img').length >= 2 && "
                               "[...document.querySelectorAll('#detail img')].every((i) => i.complete)")
        sizes = page.eval_on_selector_all("#detail img", "ims => ims.map((i) => i.naturalWidth)")
        browser.close()
    assert errors == [] and len(sizes) >= 2 and all(w > 0 for w in sizes), (errors, sizes)


@pytest.mark.slow
def test_no_element_of_the_episode_table_overflows_its_box(tea_run_dir, tmp_path):
    _chromium()
    from playwright.sync_api import sync_playwright

    from tea.report.html import overflowing

    index = build_report(tea_run_dir, figures=False, frames=False)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                    args=["--no-sandbox", "--disable-background-networking", "--disable-component-update"])
        for width in (1400, 1000, 800):  # the grid's narrowest list column is 560 px
            page = browser.new_page(viewport={"width": width, "height": 900})
            page.goto(index.as_uri())
            page.wait_for_selector("tr[data-episode]")
            assert page.locator("#episodes td").count() >= 20
            assert overflowing(page) == [], width
            # the last column is inside the list's box, not cut off by it
            wrap = page.locator("#episodes-wrap").bounding_box()
            last = page.locator("#episodes th").last.bounding_box()
            assert last["x"] + last["width"] <= wrap["x"] + wrap["width"] + 0.5, width
            page.close()
        # the check can fail: a table wider than its box is reported
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(index.as_uri())
        page.wait_for_selector("tr[data-episode]")
        page.add_style_tag(content="#episodes td{white-space:nowrap;padding:0 90px}")
        assert overflowing(page)
        browser.close()


def test_header_figures_carry_their_uncertainty(tea_run_dir):
    from tea.report.html import _kpis

    s = json.loads((tea_run_dir / "summary.json").read_text())
    kpis = dict(_kpis(s))
    assert kpis["SR"].endswith(f"(95% CI [{s['SR_ci'][0]:#.3g}, {s['SR_ci'][1]:#.3g}], Wilson)")
    assert kpis["NE"] == f"{s['NE']:.2f} ± {s['NE_se']:.2f} m" and kpis["no-stop"] == f"{s['no_stop_rate']:.0%}"
    page = build_report(tea_run_dir, frames=False, figures=False).read_text()
    assert "META.kpis" in page and json.dumps(kpis["SR"], ensure_ascii=False) in page  # the header shows them


def _worst_rows(page, n: int) -> None:
    """Add ``n`` rows with the longest values a 1,560-episode A2A run shows (greenhouse_260, sparse_plant,
    valid_stop, NE 11.96, four-digit calls) to the page's episode list, and draw it again."""
    page.evaluate("""(n) => {
      const scenes = ["farm", "greenhouse", "forest", "mountain", "garden", "village"];
      const grounds = ["paved_road", "dirt", "meadow", "sparse_plant"], types = ["valid_stop", "deviation", "no_stop"];
      for (let i = 0; i < n; i++) ROWS.push({...ROWS[0], id: scenes[i % 6] + "_" + (260 - (i % 260)), key: ROWS[0].key,
        scene: scenes[i % 6], ground: grounds[i % 4], type: types[i % 3], SR: i % 2, NE: 11.96 - (i % 997) / 100,
        ISR: 0.333, calls: 1000 + i, alarms: i % 5, subtasks: 2 + (i % 4)});
      renderList();
    }""", n)


def test_tables_read_at_1000_and_1400_px(tea_run_dir, tmp_path):
    """Issue 32: at 1000 and 1400 px no cell of the episode table or the step table breaks a word (text wraps only
    at spaces), no cell is clipped and every column is in view; and the check finds such problems when they exist."""
    _chromium()
    from playwright.sync_api import sync_playwright

    from tea.report.html import layout_problems

    index = build_report(tea_run_dir, figures=False, frames=False)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                    args=["--no-sandbox", "--disable-background-networking", "--disable-component-update"])
        for width in (1000, 1400):
            page = browser.new_page(viewport={"width": width, "height": 900})
            page.goto(index.as_uri())
            page.wait_for_selector("tr[data-episode]")
            _worst_rows(page, 30)
            page.locator('tr[data-episode="farm_1"]').click()
            page.wait_for_selector('#episode[data-loaded="farm_1"]')
            assert page.locator("#step-table tr.step[data-tick]").count() > 0
            assert page.locator("#episodes td").count() >= 300
            assert layout_problems(page) == [], width
            if width == 1000:  # the check can fail: words broken inside, a step table too wide for its box
                page.add_style_tag(content="#episodes-wrap{width:200px} #episodes td{white-space:normal;overflow-wrap:anywhere}"
                                           "#steps{max-width:260px}")
                kinds = {(d["kind"], d["where"]) for d in layout_problems(page)}
                assert ("broken word", "#episodes") in kinds and ("hidden column", "#step-table") in kinds, kinds
            page.close()
        browser.close()


def test_episode_list_pages_filters_and_sorts_at_scale(tea_run_dir):
    """1,560 episodes: one page of rows in the DOM, paging, the alarm filter and sorting over every row."""
    _chromium()
    from playwright.sync_api import sync_playwright

    index = build_report(tea_run_dir, figures=False, frames=False)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                    args=["--no-sandbox", "--disable-background-networking", "--disable-component-update"])
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(index.as_uri())
        page.wait_for_selector("tr[data-episode]")
        _worst_rows(page, 1558)
        rows = lambda: page.locator("#episodes tbody tr").count()  # noqa: E731
        assert rows() == 100 and page.text_content("#count").startswith("1560 / 1560")
        assert page.text_content("#page") == "page 1 of 16" and page.is_disabled("#prev")
        first = page.locator("#episodes tbody tr").first.get_attribute("data-episode")
        page.click("#next")
        assert page.text_content("#page") == "page 2 of 16" and page.locator("#episodes tbody tr").first.get_attribute("data-episode") != first
        page.select_option("#f-page", "250")
        assert rows() == 250 and page.text_content("#page") == "page 1 of 7"
        want = page.evaluate("ROWS.filter((r) => !(r.alarms > 0)).length")
        page.select_option("#f-alarm", "0")
        assert page.text_content("#count").startswith(f"{want} / 1560")
        assert set(page.eval_on_selector_all("#episodes tbody td:nth-child(10)", "ts => ts.map(t => t.textContent)")) <= {"0", "-"}
        page.select_option("#f-alarm", "")
        ground = page.evaluate("ROWS[0].ground")  # the options are the run's own grounds
        page.select_option("#f-ground", ground)
        shown = set(page.eval_on_selector_all("#episodes tbody td:nth-child(3)", "ts => ts.map(t => t.textContent)"))
        assert shown == {ground.replace("_", " ")}
        page.select_option("#f-ground", "")
        page.click('th[data-key="NE"]')
        ne = page.eval_on_selector_all("#episodes tbody td:nth-child(7)", "ts => ts.map(t => parseFloat(t.textContent))")
        smallest = page.evaluate("Math.min(...ROWS.map((r) => r.NE).filter((v) => typeof v === 'number'))")
        assert ne == sorted(ne) and ne[0] == pytest.approx(smallest, abs=0.006)
        browser.close()
