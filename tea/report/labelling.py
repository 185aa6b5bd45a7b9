"""A labelling page for one episode: ``tea-report label ROOT/EPISODE [--out PAGE.html]``.

One self-contained HTML file (frames inlined as JPEG data URLs, nothing fetched) whose save button downloads a
``label.json`` valid by construction (contiguous segments from 0, the last ``[STOP]`` ending at 999); its keys and
its use: docs/datasets.md. It replaces the authors' timeline video, labelled by hand in a text editor.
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
from tea.report import package_text, script_json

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
    page = (package_text("templates", "label.html")
            .replace("__TITLE__", html.escape(f"label {episode.name}"))
            .replace("__DATA__", script_json(data)))
    out = Path(out) if out is not None else episode / PAGE_NAME
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page, encoding="utf-8")
    return out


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
