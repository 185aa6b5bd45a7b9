"""A labelling page for one episode: ``tea-report label ROOT/EPISODE [--out PAGE.html]``.

One self-contained HTML file (frames inlined as JPEG data URLs, no script or style fetched): the frames on a
timeline with their times, keys to step through them and to start a segment of an action at the frame shown, the
segments as a coloured bar, and a button that saves ``label.json`` (a download made from a Blob: the browser asks
where). What it saves is valid by construction: contiguous segments from 0, the last one ``[STOP]`` ending at 999.
It replaces the authors' timeline video (the time burned into each frame, labelled by hand in a text editor).

Keys: Left / Right one frame (Shift: 1 s), Home / End (or click a frame or the bar); F forward, L left rotate,
R right rotate, W wait, S stop: the segment of that action starts at the frame shown (at 0 it sets the first
segment); X removes the boundary at the frame shown; Ctrl+S or the button saves (one segment a line). A STOP before
the last segment is valid (the validator takes it) but flagged on the page.
"""

from __future__ import annotations

import argparse
import base64
import html
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import cv2

from tea.core.types import LABEL_ACTIONS, format_time, tick_time
from tea.data.a2a import label_problems, list_frames, read_json

THUMB_W = 480
PAGE_NAME = "label.html"


def _frame_url(path: Path) -> str:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        return ""
    h = int(round(img.shape[0] * THUMB_W / img.shape[1]))
    ok, buf = cv2.imencode(".jpg", cv2.resize(img, (THUMB_W, h), interpolation=cv2.INTER_AREA),
                           [cv2.IMWRITE_JPEG_QUALITY, 80])
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode("ascii") if ok else ""


def _existing_segments(episode: Path) -> list[dict[str, Any]]:
    """The episode's label.json as [{start_ms, action}] when it is valid (to edit it), else []."""
    try:
        raw = read_json(episode / "label.json")
    except Exception:
        return []
    if label_problems(raw, strict=False):
        return []
    return [{"start": int(round(s["time_range"][0] * 1000)), "action": s["action"]} for s in raw]


def build_page(episode: Path | str, out: Path | str | None = None) -> Path:
    """Write the labelling page of ``episode`` (default: ``EPISODE/label.html``); returns its path."""
    episode = Path(episode)
    listing = list_frames(episode / "frames")
    if not listing.frames:
        raise FileNotFoundError(f"{episode / 'frames'}: no frame_S'D.jpg files to label")
    ticks = sorted(listing.frames)
    frames = [{"tick": k, "time": tick_time(k), "name": f"{format_time(k)}", "src": _frame_url(listing.frames[k])}
              for k in ticks]
    instruction = ""
    try:
        info = read_json(episode / "info.json")
        instruction = str(info.get("instruction", "")) if isinstance(info, dict) else ""
    except Exception:
        pass
    data = {"episode": episode.name, "instruction": instruction, "frames": frames,
            "segments": _existing_segments(episode), "actions": list(LABEL_ACTIONS)}
    page = (_PAGE.replace("__TITLE__", html.escape(f"label {episode.name}"))
            .replace("__DATA__", json.dumps(data).replace("</", "<\\/")))
    out = Path(out) if out is not None else episode / PAGE_NAME
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page, encoding="utf-8")
    return out


_PAGE = r"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
body{font:14px system-ui,sans-serif;margin:16px;color:#222;background:#fafafa}
h1{font-size:18px;margin:0 0 4px} .muted{color:#666}
#main{display:flex;gap:16px;align-items:flex-start}
#view img{width:640px;max-width:60vw;border:1px solid #ccc;background:#000;display:block}
#now{font-size:16px;margin:6px 0} #now b{font-size:20px}
#side{min-width:300px} kbd{border:1px solid #bbb;border-radius:3px;padding:0 4px;background:#fff;font-size:12px}
#keys td{padding:1px 6px} .sw{display:inline-block;width:10px;height:10px;border-radius:2px;margin:0 3px 0 8px;vertical-align:-1px}
#keys td.acts{line-height:1.7}
#timeline{position:relative;margin-top:14px;user-select:none}
#strip{display:flex;gap:1px;overflow-x:auto;padding-bottom:4px}
.cell{flex:0 0 auto;width:56px;text-align:center;cursor:pointer;font-size:11px;color:#555}
.cell img{width:56px;height:32px;object-fit:cover;display:block;border:2px solid transparent}
.tag{height:6px;margin:1px 0 2px;background:#e0e0e0}
.cell.cur img{border-color:#d00} .cell.cur{color:#d00;font-weight:bold}
.cell.edge span{border-left:2px solid #333;padding-left:2px}
#barwrap{position:relative;margin-top:6px;cursor:pointer}
#bar{display:flex;height:26px;border:1px solid #999;border-radius:3px;overflow:hidden}
#cursor{position:absolute;top:-3px;bottom:-3px;width:2px;margin-left:-1px;background:#d00;pointer-events:none}
.seg{height:100%;font-size:11px;line-height:26px;color:#fff;overflow:hidden;white-space:nowrap;text-align:center;
     border-right:1px solid #fff;box-sizing:border-box}
.a0{background:#2e7d32}.a1{background:#1565c0}.a2{background:#6a1b9a}.a3{background:#c62828}.a4{background:#9e9e9e}
#list{border-collapse:collapse;margin-top:6px} #list td{padding:1px 8px} #list td.n{text-align:right;font-variant-numeric:tabular-nums}
#list tr.cur{background:#fde7e7} #list th{font-weight:normal;color:#666;text-align:left;padding:1px 8px}
#msg{margin-top:8px;min-height:1.2em} #msg.bad{color:#c62828} #msg.ok{color:#2e7d32} #msg.warn{color:#b26a00}
button{font-size:15px;padding:6px 14px;cursor:pointer}
pre{background:#fff;border:1px solid #ddd;padding:6px;max-height:160px;overflow:auto;font-size:12px;margin:8px 0 0}
</style></head><body>
<h1 id="title"></h1><div id="instruction" class="muted"></div>
<div id="main">
 <div id="view"><img id="frame" alt="frame"><div id="now"></div></div>
 <div id="side">
  <table id="keys">
   <tr><td><kbd>&larr;</kbd> <kbd>&rarr;</kbd></td><td>one frame (0.2 s); with <kbd>Shift</kbd>: 1 s</td></tr>
   <tr><td><kbd>Home</kbd> <kbd>End</kbd></td><td>first / last frame</td></tr>
   <tr><td><kbd>F</kbd> <kbd>L</kbd> <kbd>R</kbd> <kbd>W</kbd> <kbd>S</kbd></td>
       <td>start a segment at this frame:</td></tr>
   <tr><td></td><td class="acts"><kbd>F</kbd><span class="sw a0"></span>FORWARD &nbsp; <kbd>L</kbd><span class="sw a1"></span>LEFT ROTATE
       &nbsp; <kbd>R</kbd><span class="sw a2"></span>RIGHT ROTATE<br><kbd>W</kbd><span class="sw a4"></span>WAIT
       &nbsp; <kbd>S</kbd><span class="sw a3"></span>STOP (the robot stops here: the last segment)</td></tr>
   <tr><td><kbd>X</kbd></td><td>remove the boundary at this frame</td></tr>
   <tr><td><kbd>Ctrl</kbd>+<kbd>S</kbd></td><td>save label.json</td></tr>
   <tr><td class="muted">mouse</td><td>click a frame or the bar to go there</td></tr>
  </table>
  <p><button id="save">save label.json</button></p>
  <div id="msg"></div>
  <table id="list"></table>
  <pre id="json"></pre>
 </div>
</div>
<div id="timeline"><div id="strip"></div><div id="barwrap"><div id="bar"></div><div id="cursor"></div></div></div>
<script id="data" type="application/json">__DATA__</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("data").textContent);
const KEY = {f: "[FORWARD]", l: "[LEFT ROTATE]", r: "[RIGHT ROTATE]", w: "[WAIT]", s: "[STOP]"};
const CLS = {"[FORWARD]": "a0", "[LEFT ROTATE]": "a1", "[RIGHT ROTATE]": "a2", "[STOP]": "a3", "[WAIT]": "a4"};
const F = D.frames, N = F.length, END_MS = 999000;
const msOf = (i) => Math.round(F[i].time * 1000);
let cur = 0;
// segments: [{start (ms), action}], sorted, the first at 0; each ends where the next starts, the last at 999 s
let segs = D.segments.length ? D.segments : [{start: 0, action: null}];

// seconds with as many decimals as they have (0.41 stays 0.41), at least one: 0.0, 1.6, 15.1
function fmt(ms) { const s = String(ms / 1000); return s.includes(".") ? s : s + ".0"; }
// the segment starting while frame i is shown ([its time, the next frame's)): labels written elsewhere may start
// between ticks (0.41 s); -1 if none
function boundaryIn(i) {
  const lo = msOf(i), hi = i + 1 < N ? msOf(i + 1) : lo + 200;
  return segs.findIndex((s) => s.start >= lo && s.start < hi);
}
function segAt(ms) { let i = 0; while (i + 1 < segs.length && segs[i + 1].start <= ms) i++; return i; }

function setAction(action) {
  const ms = msOf(cur);
  let i = cur === 0 ? 0 : boundaryIn(cur);
  if (i < 0) { i = segAt(ms) + 1; segs.splice(i, 0, {start: ms, action}); }
  else segs[i].action = action;
  merge();
  render();
}

// a segment of the same action as its predecessor is no boundary
function merge() { segs = segs.filter((s, j) => j === 0 || !s.action || s.action !== segs[j - 1].action); }

function removeBoundary() {
  const i = boundaryIn(cur);
  if (i > 0) { segs.splice(i, 1); merge(); render(); }
}

function labels() {
  return segs.map((s, i) => ({time_range: [s.start / 1000, i + 1 < segs.length ? segs[i + 1].start / 1000 : 999],
                              action: s.action}));
}

function problem() {
  if (segs.some((s) => !s.action)) return "choose an action for every segment (F L R W S), from 0 s on";
  if (segs[segs.length - 1].action !== "[STOP]") return "mark where the robot stops: S at that frame";
  return null;
}

function warning() {  // valid, but rarely meant: A2A's episodes stop once, at the end
  const i = segs.findIndex((s, j) => s.action === "[STOP]" && j + 1 < segs.length);
  return i < 0 ? null : `a [STOP] segment at ${fmt(segs[i].start)} s before the last one (X there removes it)`;
}

// label.json as A2A writes it: one segment a line
function labelText() {
  return "[\n" + labels().map((l) => `  {"time_range": [${JSON.stringify(l.time_range[0])}, ` +
    `${JSON.stringify(l.time_range[1])}], "action": ${JSON.stringify(l.action)}}`).join(",\n") + "\n]\n";
}

function render() {
  const f = F[cur];
  document.getElementById("frame").src = f.src;
  const si = segAt(msOf(cur)), a = segs[si].action;
  document.getElementById("now").innerHTML = `t = <b>${f.time.toFixed(1)} s</b> &nbsp; frame_${f.name}.jpg` +
    ` &nbsp; (${cur + 1} / ${N}) &nbsp; label: <b>${a || "none yet"}</b>`;
  document.querySelectorAll(".cell").forEach((c, i) => {
    const s = segs[segAt(msOf(i))];
    c.classList.toggle("cur", i === cur);
    c.classList.toggle("edge", boundaryIn(i) > 0);
    c.querySelector(".tag").className = "tag " + (CLS[s.action] || "");
    c.title = `${F[i].time.toFixed(1)} s: ${s.action || "no label yet"}`;
  });
  const strip = document.getElementById("strip"), cell = strip.children[cur];
  if (cell) { const l = cell.offsetLeft - strip.clientWidth / 2; strip.scrollLeft = Math.max(0, l); }
  const total = msOf(N - 1) + 200, bar = document.getElementById("bar");
  bar.innerHTML = "";
  segs.forEach((s, i) => {
    const end = Math.min(i + 1 < segs.length ? segs[i + 1].start : total, total);
    const d = document.createElement("div");
    d.className = "seg " + (CLS[s.action] || "");
    if (!s.action) d.style.background = "#fff";
    d.style.width = (100 * Math.max(0, end - s.start) / total) + "%";
    d.textContent = s.action ? s.action.replace(/[\[\]]/g, "") : "?";
    d.title = `${fmt(s.start)} s .. ${i + 1 < segs.length ? fmt(segs[i + 1].start) : "999"} s: ${s.action || "?"}`;
    d.dataset.start = s.start;
    bar.appendChild(d);
  });
  document.getElementById("cursor").style.left = (100 * (msOf(cur) + 100) / total) + "%";
  document.getElementById("list").innerHTML = "<tr><th></th><th>from s</th><th>to s</th><th>action</th></tr>" +
    labels().map((l, i) => `<tr${i === si ? ' class="cur"' : ""}><td class="n">${i}</td>` +
      `<td class="n">${fmt(Math.round(l.time_range[0] * 1000))}</td><td class="n">${l.time_range[1] === 999 ? "999" :
      fmt(Math.round(l.time_range[1] * 1000))}</td><td><span class="sw ${CLS[l.action] || ""}"></span>${l.action || "?"}` +
      `</td></tr>`).join("");
  const p = problem(), w = warning(), m = document.getElementById("msg");
  m.textContent = p || "ready to save: " + segs.length + " segments" + (w ? "; note: " + w : "");
  m.className = p ? "bad" : w ? "warn" : "ok";
  document.getElementById("json").textContent = p ? "" : labelText();
  document.body.dataset.segments = segs.length;
}

function save() {
  const p = problem();
  if (p) { render(); return; }
  const blob = new Blob([labelText()], {type: "application/json"});
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = "label.json";
  document.body.appendChild(a);
  a.click();
  setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
  document.getElementById("msg").textContent = "saved label.json: put it in the episode folder " + D.episode + "/";
}

function go(i) { cur = Math.max(0, Math.min(N - 1, i)); render(); }

document.addEventListener("keydown", (e) => {
  const k = e.key.toLowerCase();
  if ((e.ctrlKey || e.metaKey) && k === "s") { e.preventDefault(); save(); return; }
  if (e.ctrlKey || e.metaKey || e.altKey) return;
  if (e.key === "ArrowRight") go(cur + (e.shiftKey ? 5 : 1));
  else if (e.key === "ArrowLeft") go(cur - (e.shiftKey ? 5 : 1));
  else if (e.key === "Home") go(0);
  else if (e.key === "End") go(N - 1);
  else if (KEY[k]) setAction(KEY[k]);
  else if (k === "x") removeBoundary();
  else return;
  e.preventDefault();
});
document.getElementById("save").addEventListener("click", save);
document.getElementById("barwrap").addEventListener("click", (e) => {
  const r = e.currentTarget.getBoundingClientRect(), ms = (e.clientX - r.left) / r.width * (msOf(N - 1) + 200);
  let i = 0;
  while (i + 1 < N && msOf(i + 1) <= ms) i++;  // the frame shown at that time
  go(i);
});

document.getElementById("title").textContent = "label " + D.episode;
document.getElementById("instruction").textContent = D.instruction;
const strip = document.getElementById("strip");
F.forEach((f, i) => {
  const c = document.createElement("div");
  c.className = "cell";
  c.innerHTML = `<img alt="" src="${f.src}"><div class="tag"></div><span>${f.time.toFixed(1)}</span>`;
  c.addEventListener("click", () => go(i));
  strip.appendChild(c);
});
render();
document.body.dataset.ready = "1";
</script></body></html>
"""


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.labelling") -> int:
    ap = argparse.ArgumentParser(prog=prog, description="Write a self-contained HTML page to label one episode "
                                                        "(keys to step and mark segments; saves label.json).")
    ap.add_argument("episode", type=Path, help="the episode folder (ROOT/{place}_{n}) with frames/")
    ap.add_argument("--out", type=Path, help=f"the page (default: EPISODE/{PAGE_NAME})")
    args = ap.parse_args(argv)
    try:
        page = build_page(args.episode, args.out)
    except (FileNotFoundError, OSError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    print(f"{page}: open it in a browser, label, save label.json into {args.episode}/, then tea-validate "
          f"{args.episode.parent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
