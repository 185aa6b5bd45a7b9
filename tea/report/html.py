"""A static episode browser for one run folder: ``python -m tea.report.html RUN_DIR`` -> ``RUN_DIR/report/index.html``.

Open it from disk or serve the run folder (``python -m http.server -d RUN_DIR``). Vanilla HTML / CSS / JS, no CDN,
nothing fetched: the page holds the summary, the paper-layout tables, the figures and the episode list; each
episode's steps live in ``report/episodes/<id>.js`` (a script tag, so it also works from ``file://``) and are
loaded when the episode is clicked. Per step: action vs label (right or wrong), the alarm, S+ / S-, the rethink, the
frame (a thumbnail copied from the dataset when it can be found), the decision and classifier thoughts, and the
evidence images (overlays O_i and the map with the zone) referenced in place from ``RUN_DIR/{episode}/evidence``.
"""

from __future__ import annotations

import argparse
import html
import json
import shutil
import sys
from pathlib import Path
from typing import Any, Sequence
from urllib.parse import quote

from tea.core.records import error_rows
from tea.report import package_text, script_json
from tea.score.protocol import fmt_ci, fmt_m, fmt_pm, fmt_rate, label_action_at, prediction_right
from tea.report.episodes import _json, dataset_episode, dataset_root, episode_dirs, episode_row, iter_evidence
from tea.report.episodes import read_steps
from tea.report.figures import make_figures
from tea.report.tables import _cell as cell
from tea.report.tables import _kind as column_kind
from tea.report.tables import _shown_header as shown_header
from tea.report.tables import build, load_runs

REPORT_DIR = "report"
THUMB_W = 320


def episode_steps(run_dir: Path, ep_dir: Path, report: Path, data_root: Path | None, frames: bool) -> list[dict]:
    """Every step of one episode as plain data for the page (paths relative to report/)."""

    episode = dataset_episode(data_root, ep_dir.name, strict=False)
    evidence = {d.get("time"): (folder, d) for folder, d in iter_evidence(ep_dir)}
    thumbs = report / "frames" / ep_dir.name
    out = []
    for s in read_steps(ep_dir):
        tick = s.get("tick")
        dec = s.get("decision") or {}
        re = s.get("rethink") or {}
        row: dict[str, Any] = {
            "tick": tick, "time": s.get("time"), "action": s.get("action"), "decided": dec.get("action"),
            "alarm": s.get("alarm"), "s_plus": s.get("s_plus"), "s_minus": s.get("s_minus"),
            "rethink": bool(s.get("rethink")), "decision_thought": dec.get("thought"),
            "rethink_thought": re.get("thought"), "tea_thought": s.get("tea_thought"),
            "positive": s.get("positive"), "negative": s.get("negative"), "states": s.get("states"),
            "n_segments": s.get("n_segments"),
        }
        if episode is not None and isinstance(tick, int):
            row["label"] = label_action_at(episode.labels, tick)
            row["right"] = prediction_right(episode.labels, tick, s.get("action"))
            if frames:
                row["frame"] = _thumb(episode, tick, thumbs)
        ev = evidence.get(s.get("time"))
        if ev is not None:
            folder, d = ev
            rel = Path("..") / folder.relative_to(run_dir)
            row["evidence"] = {  # URLs, percent-encoded: a folder named "a #1" or "b%2" still loads
                "image": _url(rel / "image.jpg"), "map": _url(rel / "map.png"),
                "overlays": [_url(rel / p.name) for p in sorted(folder.glob("segment_*.jpg"))],
            }
            row["tea_thought"] = row["tea_thought"] or d.get("tea_thought")
        out.append(row)
    return out


def _thumb(episode, tick: int, folder: Path) -> str | None:
    import cv2

    dst = folder / f"{tick:05d}.jpg"
    if not dst.exists():
        try:
            src = episode.frame_path(tick)
        except KeyError:
            return None
        # the JPEG decoder scales by 1/2 while decoding (A2A's 640 px frames: exactly THUMB_W), several times cheaper
        # than a full decode and a resize: at 1,560 episodes this is most of the report's build time
        img = cv2.imread(str(src), cv2.IMREAD_REDUCED_COLOR_2) if src.is_file() else None
        if img is not None and img.shape[1] < THUMB_W:
            img = cv2.imread(str(src))
        if img is None:
            return None
        folder.mkdir(parents=True, exist_ok=True)
        if img.shape[1] != THUMB_W:
            h = int(round(img.shape[0] * THUMB_W / img.shape[1]))
            img = cv2.resize(img, (THUMB_W, h), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(dst), img, [cv2.IMWRITE_JPEG_QUALITY, 80])
    return _url(Path("frames") / folder.name / dst.name)


def _url(rel: Path | str) -> str:
    """A relative path as a URL path: each part percent-encoded ("#", "%", "?", spaces, newlines...)."""
    return "/".join(quote(part, safe="") if part != ".." else part for part in Path(rel).parts)


def _tables_html(run_dir: Path) -> str:
    parts = []
    for t in build(load_runs([run_dir]), paper=True):
        head = "".join(f"<th>{html.escape(shown_header(h))}</th>" for h in t.header)
        kinds = [column_kind(h) for h in t.header]
        body = "".join("<tr>" + "".join(f"<td>{html.escape(cell(c, k))}</td>" for c, k in zip(r, kinds)) + "</tr>"
                       for r in t.display_rows())
        notes = "".join(f'<div class="muted">{html.escape(n)}</div>' for n in t.notes + ([t.caption] if t.caption else []))
        parts.append(f'<details class="tbl"><summary>{html.escape(t.title)}</summary>'
                     f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>{notes}</details>")
    return "\n".join(parts)


def _kpis(s: dict[str, Any]) -> list[list[str]]:
    """The header's figures as display text, each with its uncertainty (tea.score.stats)."""
    ci, ns = s.get("SR_ci"), s.get("no_stop_rate")
    sr = fmt_rate(s.get("SR")) + (f" (95% CI {fmt_ci(ci)}, Wilson)" if ci else "")
    out = [["SR", sr], ["NE", fmt_pm(s.get("NE"), s.get("NE_se"))], ["ISR", fmt_rate(s.get("ISR"))]]
    if ns is not None:
        out += [["no-stop", f"{ns:.0%}"], ["if stopped", f"NE {fmt_m(s.get('NE_stopped'))}, ISR {fmt_rate(s.get('ISR_stopped'))}"]]
    return out


def skipped_html(summary: dict[str, Any]) -> str:
    """The episodes the dataset refused before the run (summary.json's ``skipped``): each with its file and rule."""
    skipped = error_rows(summary.get("skipped") or [])
    if not skipped:
        return ""
    items = "".join(f"<li><b>{html.escape(str(e.episode or '?'))}</b>: <code>{html.escape(str(e.path or ''))}"
                    f"</code>: {html.escape(str(e.reason or ''))}</li>" for e in skipped)
    return (f'<details class="tbl" id="skipped"><summary>skipped episodes ({len(skipped)}): refused by the dataset '
            f"check, not scored</summary><ul>{items}</ul></details>")


def build_report(run_dir: Path | str, frames: bool = True, figures: bool = True, data_root: Path | None = None) -> Path:
    """Write RUN_DIR/report/ (index.html, episodes/*.js, frames/, figures/); returns index.html."""

    run_dir = Path(run_dir).resolve()
    s = _json(run_dir / "summary.json", {}) or {}
    if not s and not episode_dirs(run_dir):
        raise FileNotFoundError(f"{run_dir}: not a run folder (no summary.json and no finished episode)")
    report = run_dir / REPORT_DIR
    if (report / "episodes").exists():
        shutil.rmtree(report / "episodes")
    (report / "episodes").mkdir(parents=True, exist_ok=True)
    root = data_root or dataset_root(run_dir)
    rows = []
    for d in episode_dirs(run_dir):
        row = episode_row(d).to_json()
        row["key"] = d.name  # the folder (and step file) name; the id may differ from it
        steps = episode_steps(run_dir, d, report, root, frames)
        row["n_steps"] = len(steps)
        rows.append(row)
        (report / "episodes" / f"{d.name}.js").write_text(
            f"window.teaEpisodeLoaded({script_json(d.name)}, {script_json(steps)});\n", encoding="utf-8")
    figs: list[str] = []
    if figures and s:
        try:
            figs = [str(p.relative_to(report)) for p in make_figures([run_dir], report / "figures") if p.suffix == ".png"]
        except Exception as e:  # figures are a nicety: the browser still works without them
            print(f"figures skipped: {type(e).__name__}: {e}")
    case = run_dir / "case_study.png"
    if case.is_file():
        figs.append("../case_study.png")
    figs = [_url(f) for f in figs]
    meta = {
        "name": s.get("name") or run_dir.name, "agent": s.get("agent"), "models": s.get("models"),
        "stand_in": s.get("stand_in"), "SR": s.get("SR"), "NE": s.get("NE"), "ISR": s.get("ISR"),
        "kpis": _kpis(s),
        "count": s.get("count"), "types": s.get("types"), "model_calls": s.get("model_calls"),
        "protocol": (s.get("protocol") or {}).get("name"), "data_root": str(root) if root else None,
        "traversability": s.get("traversability"),
    }
    page = (package_text("templates", "report.html").replace("__TITLE__", html.escape(f"tea report: {meta['name']}"))
            .replace("__TABLES__", (_tables_html(run_dir) if s else "") + skipped_html(s))
            .replace("__FIGURES__", "".join(f'<a href="{html.escape(f)}"><img class="fig" src="{html.escape(f)}" '
                                            f'alt="{html.escape(Path(f).stem)}" title="full size: click"></a>'
                                            for f in figs))
            .replace("__META__", script_json(meta)).replace("__ROWS__", script_json(rows)))
    index = report / "index.html"
    index.write_text(page, encoding="utf-8")
    return index


def screenshot(index: Path, png: Path, click_first: bool = True, chromium: str = "/usr/bin/chromium",
               episode: str | None = None, full_page: bool = False, width: int = 1400) -> dict[str, Any]:
    """Open the page in headless Chromium (Playwright driving the system browser) ``width`` px wide, click an episode
    (the first with an alarm) and its first alarm step, save a screenshot; returns the console errors, what was on
    the page and its layout problems (``layout_problems``)."""
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True,
                                    args=["--no-sandbox", "--disable-background-networking", "--disable-component-update"])
        page = browser.new_page(viewport={"width": width, "height": 1000})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(Path(index).resolve().as_uri())
        page.wait_for_selector("tr[data-episode]")
        rows = page.locator("tr[data-episode]").count()
        # the first episode with an alarm (the interesting view), else the first one
        data = json.loads(page.locator("#rows").text_content() or "[]")
        first = episode or next((r["id"] for r in data if r.get("alarms")), None) or \
            page.locator("tr[data-episode]").first.get_attribute("data-episode")
        steps = 0
        if click_first:
            page.locator(f'tr[data-episode="{first}"]').click()
            page.wait_for_selector(f'#episode[data-loaded="{first}"]')
            steps = page.locator("#steps .step[data-tick]").count()
            if steps:
                alarm = page.locator("#timeline .tl.alarm")
                (alarm.first if alarm.count() else page.locator("#steps .step[data-tick]").nth(min(3, steps - 1))).click()
                page.wait_for_selector("#detail .detail-step")
        # images that did not load (a path not percent-encoded, a file missing)
        page.wait_for_load_state("load")
        page.wait_for_function("() => [...document.images].every((i) => i.complete)")
        images = page.locator("img").count()
        broken = page.eval_on_selector_all("img", "ims => ims.filter(i => i.naturalWidth === 0)"
                                                  ".map(i => i.getAttribute('src'))")
        over = overflowing(page)
        layout = layout_problems(page)
        Path(png).parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(png), full_page=full_page)
        browser.close()
    return {"errors": errors, "rows": rows, "first": first, "steps": steps, "images": images,
            "broken_images": broken, "overflow": over, "layout": layout}


# every element of the episode list whose content is wider than its box (scrollWidth > clientWidth): cells that
# clip their text, and the list's container when the table is wider than it (its last column cut off)
OVERFLOW_JS = """() => [...document.querySelectorAll('#episodes-wrap, #episodes th, #episodes td')]
  .filter((e) => e.scrollWidth > e.clientWidth + 0.5)
  .map((e) => ({tag: e.tagName, text: e.textContent.slice(0, 40), scroll: e.scrollWidth, client: e.clientWidth}))"""


def overflowing(page) -> list[dict[str, Any]]:
    """Elements of the episode table that overflow their box, on a Playwright page showing the report."""
    return page.evaluate(OVERFLOW_JS)


def layout_problems(page) -> list[dict[str, Any]]:
    """What a reader at this width would see wrong in the episode and step tables on a Playwright page
    (templates/layout.js): a "broken word" (a cell's text goes to a new line other than at a space), a "clipped"
    cell (content wider than its box), a "hidden column" (a header outside its table's visible box, or a table
    wider than it). [] when every cell wraps only at spaces and every column is in view."""
    return page.evaluate(package_text("templates", "layout.js"))


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.html") -> int:
    ap = argparse.ArgumentParser(prog=prog, description="Write RUN_DIR/report/index.html, "
                                 "a static episode browser (open it from disk).")
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--data", type=Path, help="the dataset root, for frames and labels (default: from config.yaml)")
    ap.add_argument("--no-frames", action="store_true", help="do not copy frame thumbnails")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--screenshot", type=Path, help="also open it in headless Chromium and save a PNG (needs playwright)")
    ap.add_argument("--width", type=int, default=1400, help="the screenshot's window width in px (default 1400)")
    a = ap.parse_args(argv)
    try:
        index = build_report(a.run_dir, frames=not a.no_frames, figures=not a.no_figures, data_root=a.data)
    except FileNotFoundError as e:
        print(e, file=sys.stderr)
        return 2
    print(index)
    if a.screenshot:
        res = screenshot(index, a.screenshot, width=a.width)
        print(f"{a.screenshot}: {res['rows']} episodes, {res['steps']} steps of {res['first']}, "
              f"{len(res['errors'])} console errors, {len(res['broken_images'])} broken images, "
              f"{len(res['overflow'])} overflowing cells, {len(res['layout'])} layout problems "
              "(broken words, clipped cells, hidden columns)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
