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
from tea.data.a2a import load_episode
from tea.score.protocol import fmt_ci, fmt_m, fmt_pm, fmt_rate, label_action_at, prediction_right
from tea.report.episodes import dataset_root  # noqa: F401  (re-exported: the browser's data root)
from tea.report.episodes import episode_dirs, episode_row, iter_evidence, read_steps, run_info
from tea.report.figures import make_figures
from tea.report.tables import _cell as cell
from tea.report.tables import _kind as column_kind
from tea.report.tables import _shown_header as shown_header
from tea.report.tables import build, load_runs

REPORT_DIR = "report"
THUMB_W = 320


def _js_json(obj: Any) -> str:
    """JSON safe inside a <script> element."""
    return json.dumps(obj, ensure_ascii=False).replace("</", "<\\/").replace("<!--", "<\\!--")


def _evidence_by_time(ep_dir: Path) -> dict[str, tuple[Path, dict]]:
    return {d.get("time"): (folder, d) for folder, d in iter_evidence(ep_dir)}


def episode_steps(run_dir: Path, ep_dir: Path, report: Path, data_root: Path | None, frames: bool) -> list[dict]:
    """Every step of one episode as plain data for the page (paths relative to report/)."""

    episode = None
    if data_root is not None and (data_root / ep_dir.name / "label.json").is_file():
        try:
            episode = load_episode(data_root / ep_dir.name, strict=False)
        except Exception:
            episode = None

    evidence = _evidence_by_time(ep_dir)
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


def _cell(c: Any) -> str:
    return cell(c)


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
    info = run_info(run_dir)
    if not info["summary"] and not episode_dirs(run_dir):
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
            f"window.teaEpisodeLoaded({_js_json(d.name)}, {_js_json(steps)});\n", encoding="utf-8")
    figs: list[str] = []
    if figures and info["summary"]:
        try:
            figs = [str(p.relative_to(report)) for p in make_figures([run_dir], report / "figures") if p.suffix == ".png"]
        except Exception as e:  # figures are a nicety: the browser still works without them
            figs = []
            print(f"figures skipped: {type(e).__name__}: {e}")
    case = run_dir / "case_study.png"
    if case.is_file():
        figs.append("../case_study.png")
    figs = [_url(f) for f in figs]
    s = info["summary"]
    meta = {
        "name": s.get("name") or run_dir.name, "agent": s.get("agent"), "models": s.get("models"),
        "stand_in": s.get("stand_in"), "SR": s.get("SR"), "NE": s.get("NE"), "ISR": s.get("ISR"),
        "kpis": _kpis(s),
        "count": s.get("count"), "types": s.get("types"), "model_calls": s.get("model_calls"),
        "protocol": (s.get("protocol") or {}).get("name"), "data_root": str(root) if root else None,
        "traversability": s.get("traversability"),
    }
    page = (_PAGE.replace("__TITLE__", html.escape(f"tea report: {meta['name']}"))
            .replace("__TABLES__", (_tables_html(run_dir) if info["summary"] else "") + skipped_html(s))
            .replace("__FIGURES__", "".join(f'<a href="{html.escape(f)}"><img class="fig" src="{html.escape(f)}" '
                                            f'alt="{html.escape(Path(f).stem)}" title="full size: click"></a>'
                                            for f in figs))
            .replace("__META__", _js_json(meta)).replace("__ROWS__", _js_json(rows)))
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


# What a reader at this width would see wrong in the episode table and the step table:
# - "broken word": a cell whose text goes to a new line other than at a space (each character's line, from a Range);
# - "clipped": a cell whose content is wider than its box;
# - "hidden column": a header outside its table's visible box, or a table wider than that box (a scrolled-off column).
LAYOUT_JS = """() => {
  const out = [], tables = [["#episodes-wrap", "#episodes"], ["#steps", "#step-table"]];
  for (const [boxSel, tableSel] of tables) {
    const box = document.querySelector(boxSel), table = document.querySelector(tableSel);
    if (!box || !table || !table.getClientRects().length) continue;
    const b = box.getBoundingClientRect();
    if (box.scrollWidth > box.clientWidth + 0.5)
      out.push({kind: "hidden column", where: tableSel, text: "table " + box.scrollWidth + " px in " + box.clientWidth});
    for (const th of table.querySelectorAll("thead th")) {
      const r = th.getBoundingClientRect();
      if (r.width < 1 || r.right > b.right + 0.5 || r.left < b.left - 0.5)
        out.push({kind: "hidden column", where: tableSel, text: th.textContent});
    }
    for (const c of table.querySelectorAll("th, td")) {
      if (c.scrollWidth > c.clientWidth + 0.5) out.push({kind: "clipped", where: tableSel, text: c.textContent.slice(0, 40)});
      const walk = document.createTreeWalker(c, NodeFilter.SHOW_TEXT);
      let top = null, prev = " ";
      for (let n = walk.nextNode(); n; n = walk.nextNode()) {
        const t = n.textContent;
        for (let i = 0; i < t.length; i++) {
          const rg = document.createRange(); rg.setStart(n, i); rg.setEnd(n, i + 1);
          const rs = rg.getClientRects(); if (!rs.length) continue;  // collapsed white space
          const y = rs[0].top + rs[0].height / 2;
          if (top !== null && Math.abs(y - top) > rs[0].height / 2 && prev !== " " && t[i] !== " ")
            out.push({kind: "broken word", where: tableSel, text: c.textContent.slice(0, 40)});
          top = y; prev = t[i];
        }
      }
    }
  }
  return out;
}"""


def layout_problems(page) -> list[dict[str, Any]]:
    """Broken words, clipped cells and hidden columns of the episode and step tables on a Playwright page
    (``LAYOUT_JS``); [] when every cell wraps only at spaces and every column is in view."""
    return page.evaluate(LAYOUT_JS)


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


_PAGE = r"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__</title>
<link rel="icon" href="data:,">
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>
body{font:14px/1.4 system-ui,-apple-system,Segoe UI,sans-serif;margin:0;color:#222;background:#fafaf7}
header{padding:10px 18px;background:#2f4f3a;color:#fff} header h1{font-size:18px;margin:0 0 4px}
header .kpi{display:inline-block;margin-right:18px} .standin{background:#c0392b;padding:1px 6px;border-radius:3px}
main{display:grid;grid-template-columns:minmax(600px,48%) minmax(0,1fr);gap:12px;padding:12px}
section{background:#fff;border:1px solid #ddd;border-radius:6px;padding:8px 10px;overflow:auto}
#summary{grid-column:1/3} .fig{width:min(560px,100%);height:auto;margin:4px;border:1px solid #eee;vertical-align:top}
#steps{max-height:46vh;overflow:auto}
#step-table{width:100%} #step-table th,#step-table td{white-space:nowrap} #step-table th{cursor:default}
table{border-collapse:collapse;font-size:12.5px} th,td{padding:2px 6px;border-bottom:1px solid #eee;text-align:left}
th{cursor:pointer;background:#f3f3ee;position:sticky;top:0} tr[data-episode]{cursor:pointer}
tr[data-episode]:hover{background:#eef6ee} tr.sel{background:#d8ecd8!important}
.filters{display:flex;gap:6px;flex-wrap:wrap;margin-bottom:6px} .filters *{font-size:12.5px}
#episodes-wrap{max-height:70vh;overflow:auto}
#episodes{width:100%} #episodes th,#episodes td{padding:2px 4px;white-space:nowrap}
#episodes td.words{white-space:normal;overflow-wrap:normal;word-break:keep-all} /* wraps at its spaces only */
.pager{display:flex;gap:6px;align-items:center;margin:4px 0} .pager *{font-size:12.5px}
#episodes td:nth-child(4),#episodes td:nth-child(n+6),#episodes th:nth-child(4),#episodes th:nth-child(n+6){text-align:right}
.timeline{display:flex;flex-wrap:wrap;gap:2px;margin:6px 0}
.tl{width:12px;height:22px;border-radius:2px;background:#bbb;position:relative;cursor:pointer}
.tl.right{background:#5aa55a}.tl.wrong{background:#d9534f}.tl.alarm::after{content:"";position:absolute;left:3px;top:-6px;width:6px;height:6px;border-radius:3px;background:#f0ad4e}
.tl.rethink{outline:2px solid #333}
tr.step[data-tick]{cursor:pointer} tr.step[data-tick]:hover{background:#f5f5ef} tr.step.on{background:#e4efe4}.bad{color:#c0392b}.ok{color:#2e7d32}
#detail img{max-width:300px;max-height:170px;margin:2px;border:1px solid #ddd}.thought{white-space:pre-wrap;background:#f7f7f2;padding:6px;border-radius:4px;margin:4px 0}
.muted{color:#888} details.tbl{margin:4px 0}
/* narrower than 1200 px: the list above the episode, both full width (no column cut, no word broken) */
@media (max-width:1199px){main{grid-template-columns:minmax(0,1fr)} #summary{grid-column:1}}
</style></head>
<body>
<header><h1 id="title"></h1><div id="kpis"></div></header>
<main>
<section id="list">
 <div class="filters">
  <input id="q" placeholder="filter id..." size="10">
  <select id="f-scene"><option value="">all scenes</option></select>
  <select id="f-ground"><option value="">all grounds</option></select>
  <select id="f-type"><option value="">all verdicts</option></select>
  <select id="f-alarm"><option value="">alarms any</option><option value="1">with alarms</option><option value="0">no alarm</option></select>
  <select id="f-sr"><option value="">SR any</option><option value="1">SR 1</option><option value="0">SR 0</option></select>
  <span id="count" class="muted"></span>
 </div>
 <div id="episodes-wrap"><table id="episodes"><thead><tr></tr></thead><tbody></tbody></table></div>
 <div class="pager"><button id="prev" type="button">&lsaquo; prev</button><span id="page" class="muted"></span>
  <button id="next" type="button">next &rsaquo;</button>
  <select id="f-page" title="episodes per page"><option>50</option><option selected>100</option><option>250</option><option>1000</option></select></div>
</section>
<section id="episode" data-loaded="">
 <div id="ep-head" class="muted">Click an episode to see its steps.</div>
 <div id="timeline" class="timeline"></div>
 <div id="detail"></div>
 <div id="steps"></div>
</section>
<section id="summary"><details open><summary><b>figures</b></summary><div id="figs">__FIGURES__</div></details>__TABLES__</section>
</main>
<script id="meta" type="application/json">__META__</script>
<script id="rows" type="application/json">__ROWS__</script>
<script>
"use strict";
const META = JSON.parse(document.getElementById("meta").textContent);
const ROWS = JSON.parse(document.getElementById("rows").textContent);
// [key, header, header's title]: short headers (with their meaning as a title) so the table fits at 1000 px
const COLS = [["id","episode"],["scene","scene"],["ground","ground"],["subtasks","sub.","subtasks"],["type","verdict"],
              ["SR","SR","success rate (NE < 2 m)"],["NE","NE","navigation error (m)"],["ISR","ISR","subtask success rate"],
              ["calls","calls","model calls"],["alarms","alarms","TEA alarms"]];
const WORDS = new Set(["ground", "type"]);  // snake_case values shown with spaces: they wrap there, never inside a word
const $ = (s) => document.querySelector(s);
const el = (tag, attrs, text) => { const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text !== undefined && text !== null) e.textContent = text; return e; };
const fmt = (v) => v === null || v === undefined ? "-" : (typeof v === "number" && !Number.isInteger(v) ? v.toFixed(2) : String(v));
let sortKey = null, sortDir = 1, current = null, STEPS = [], page = 0;
const show = (key, v) => WORDS.has(key) && typeof v === "string" ? v.replace(/_/g, " ") : fmt(v);

function header() {
  $("#title").textContent = META.name + (META.agent ? "  [" + META.agent + "]" : "");
  const k = $("#kpis");
  const kpis = META.kpis || [["SR", fmt(META.SR)], ["NE", fmt(META.NE)], ["ISR", fmt(META.ISR)]];
  for (const [n, v] of [...kpis, ["episodes", fmt(META.count)], ["model calls", fmt(META.model_calls)],
                        ["protocol", fmt(META.protocol)]]) {
    k.appendChild(el("span", {class: "kpi"}, n + " " + v));
  }
  if (META.stand_in) k.appendChild(el("span", {class: "standin"}, "heuristic stand-in: not a paper result"));
  document.title = "tea report: " + META.name;
}

function filters() {
  const opts = (key, sel) => [...new Set(ROWS.map((r) => r[key]).filter((v) => v !== null && v !== undefined))]
    .sort().forEach((v) => $(sel).appendChild(el("option", {value: v}, show(key, v))));
  opts("scene", "#f-scene"); opts("ground", "#f-ground"); opts("type", "#f-type");
  for (const s of ["#q", "#f-scene", "#f-ground", "#f-type", "#f-alarm", "#f-sr", "#f-page"])
    $(s).addEventListener("input", () => { page = 0; renderList(); });
  $("#prev").addEventListener("click", () => { page -= 1; renderList(); });
  $("#next").addEventListener("click", () => { page += 1; renderList(); });
  const tr = $("#episodes thead tr");
  for (const [key, head, title] of COLS) {
    const th = el("th", title ? {"data-key": key, title: title} : {"data-key": key}, head);
    th.addEventListener("click", () => { sortDir = sortKey === key ? -sortDir : 1; sortKey = key; page = 0; renderList(); });
    tr.appendChild(th);
  }
}

function renderList() {
  const q = $("#q").value.trim().toLowerCase(), sc = $("#f-scene").value, gr = $("#f-ground").value,
        ty = $("#f-type").value, sr = $("#f-sr").value, al = $("#f-alarm").value;
  let rows = ROWS.filter((r) => (!q || r.id.toLowerCase().includes(q)) && (!sc || r.scene === sc) &&
    (!gr || r.ground === gr) && (!ty || r.type === ty) && (sr === "" || String(r.SR) === sr) &&
    (al === "" || (al === "1") === (r.alarms > 0)));
  if (sortKey) rows = rows.slice().sort((a, b) => {
    const x = a[sortKey], y = b[sortKey];
    if (x === y) return 0; if (x === null || x === undefined) return 1; if (y === null || y === undefined) return -1;
    return (x < y ? -1 : 1) * sortDir; });
  // one page of rows in the DOM (a 1,560-episode run stays fast); sorting and filters cover every row
  const size = parseInt($("#f-page").value, 10) || 100, pages = Math.max(1, Math.ceil(rows.length / size));
  page = Math.min(Math.max(page, 0), pages - 1);
  const tb = $("#episodes tbody"), frag = document.createDocumentFragment();
  for (const r of rows.slice(page * size, (page + 1) * size)) {
    const tr = el("tr", {"data-episode": r.id});
    if (r.id === current) tr.classList.add("sel");
    for (const [key] of COLS) tr.appendChild(el("td", WORDS.has(key) ? {class: "words"} : {}, show(key, r[key])));
    tr.addEventListener("click", () => openEpisode(r.id));
    frag.appendChild(tr);
  }
  tb.textContent = ""; tb.appendChild(frag);
  $("#count").textContent = rows.length + " / " + ROWS.length + " episodes";
  $("#page").textContent = "page " + (page + 1) + " of " + pages;
  $("#prev").disabled = page === 0; $("#next").disabled = page >= pages - 1;
}

function openEpisode(id) {
  current = id;
  document.querySelectorAll("tr[data-episode]").forEach((tr) => tr.classList.toggle("sel", tr.dataset.episode === id));
  $("#ep-head").textContent = "loading " + id + " ...";
  const old = document.getElementById("episode-script"); if (old) old.remove();
  const key = (ROWS.find((x) => x.id === id) || {}).key || id;
  const s = el("script", {id: "episode-script", src: "episodes/" + encodeURIComponent(key) + ".js"});
  s.onerror = () => { $("#ep-head").textContent = id + ": its step file is missing (rebuild the report)"; };
  document.body.appendChild(s);
}

window.teaEpisodeLoaded = function (key, steps) {
  const r = ROWS.find((x) => (x.key || x.id) === key) || {};
  const id = r.id || key;
  if (id !== current) return;
  STEPS = steps;
  $("#ep-head").textContent = id + ": " + (r.scene || "") + " / " + (r.ground || "-") + ", " + fmt(r.subtasks) +
    " subtasks, verdict " + fmt(r.type) + ", SR " + fmt(r.SR) + ", NE " + fmt(r.NE) + " m, " + steps.length + " steps";
  const tl = $("#timeline"); tl.textContent = "";
  const list = $("#steps"); list.textContent = "";
  const table = el("table", {id: "step-table"}), thead = el("thead", {}), htr = el("tr", {}), body = el("tbody", {});
  [["time", "s"], ["action"], ["label"], ["judge", "action vs label"], ["alarm S+/S-", "TEA alarm, S+ / S-"], ["rethink"]]
    .forEach(([h, t]) => htr.appendChild(el("th", t ? {title: t} : {}, h)));
  thead.appendChild(htr); table.appendChild(thead); table.appendChild(body); list.appendChild(table);
  steps.forEach((st, i) => {
    const cls = ["tl", st.right === true ? "right" : st.right === false ? "wrong" : "", st.alarm ? "alarm" : "",
                 st.rethink ? "rethink" : ""].filter(Boolean).join(" ");
    const t = el("div", {class: cls, title: st.time + " " + (st.action || "null")}); t.addEventListener("click", () => showStep(i));
    tl.appendChild(t);
    const row = el("tr", {class: "step", "data-tick": st.tick});
    row.appendChild(el("td", {}, st.time));
    row.appendChild(el("td", {}, st.action || "null"));
    row.appendChild(el("td", {}, st.label || "-"));
    row.appendChild(el("td", {class: st.right === false ? "bad" : "ok"}, st.right === undefined ? "-" : st.right ? "right" : "wrong"));
    row.appendChild(el("td", {}, st.s_minus === null || st.s_minus === undefined ? "-" :
      (st.alarm ? "ON " : "off ") + fmt(st.s_plus) + " / " + fmt(st.s_minus)));
    row.appendChild(el("td", {}, st.rethink ? (st.decided + " -> " + st.action) : ""));
    row.addEventListener("click", () => showStep(i));
    body.appendChild(row);
  });
  $("#detail").textContent = "";
  $("#episode").setAttribute("data-loaded", id);
};

function showStep(i) {
  const st = STEPS[i]; if (!st) return;
  document.querySelectorAll("#steps .step[data-tick]").forEach((r, j) => r.classList.toggle("on", j === i));
  const d = $("#detail"); d.textContent = "";
  const box = el("div", {class: "detail-step"});
  box.appendChild(el("h3", {}, "t = " + st.time + ": " + (st.decided || "null") + (st.rethink ? " -> " + st.action : "") +
    (st.label ? "  (label " + st.label + ")" : "")));
  const imgs = el("div", {});
  const add = (src, alt) => { if (src) { const im = el("img", {src: src, alt: alt, title: alt}); imgs.appendChild(im); } };
  add(st.frame || (st.evidence && st.evidence.image), "frame");
  if (st.evidence) { add(st.evidence.map, "traversability map with the alarming zone");
                     st.evidence.overlays.forEach((o, j) => add(o, "O_" + (j + 1))); }
  box.appendChild(imgs);
  if (!st.evidence && st.s_minus !== null && st.s_minus !== undefined)
    box.appendChild(el("div", {class: "muted"}, "no evidence kept for this step (evidence.save=tea keeps every TEA step)"));
  const th = (title, text) => { if (text) { box.appendChild(el("b", {}, title)); box.appendChild(el("div", {class: "thought"}, text)); } };
  th("decision thought", st.decision_thought);
  if (st.s_minus !== null && st.s_minus !== undefined)
    th("classifier thought (G+ " + JSON.stringify(st.positive) + ", G- " + JSON.stringify(st.negative) + ", S+ " +
       fmt(st.s_plus) + ", S- " + fmt(st.s_minus) + ", alarm " + (st.alarm ? "on" : "off") + ")", st.tea_thought || "(none)");
  th("rethinking thought", st.rethink_thought);
  if (st.states) box.appendChild(el("div", {class: "muted"}, "subtask states: " + st.states.join(", ")));
  d.appendChild(box);
}

header(); filters(); renderList();
</script>
</body></html>
"""

if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
