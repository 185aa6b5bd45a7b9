"""A robot's control loop against tea-serve, replaying one recorded A2A episode as if its camera sent the frames.

    tea-serve serve.port=8765 &                     # the default config (stand-in models), or vlm=... segmenter=...
    python examples/robot_loop.py DATA_ROOT/farm_1 [--url ws://127.0.0.1:8765/v1/policy]

Every 0.2 s tick: send the frame's JPEG bytes, get the action (and TEA's alarm evidence), act on it. Ends at the
agent's third [STOP] or the last frame. Set TEA_SERVE_TOKEN when the server has a token.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from tea.serve.client import PolicyClient


def frames_of(episode: Path) -> list[tuple[int, Path]]:
    """(tick, path) of ``frames/frame_S'D.jpg``, in time order."""
    out = []
    for p in (episode / "frames").glob("frame_*.jpg"):
        s, d = p.stem[len("frame_"):].split("'")
        out.append((int(s) * 5 + int(d) // 2, p))
    return sorted(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("episode", type=Path, help="an A2A episode folder (info.json, frames/)")
    ap.add_argument("--url", default="ws://127.0.0.1:8765/v1/policy")
    args = ap.parse_args()
    info = json.loads((args.episode / "info.json").read_text())
    with PolicyClient(args.url, token=os.environ.get("TEA_SERVE_TOKEN")) as robot:
        print(f"server: {robot.hello['agent']}{' (stand-in models)' if robot.hello['stand_in'] else ''}")
        for s in robot.start(info.get("episode_id", args.episode.name), info["instruction"]):
            print(f"  subtask {s['step']}: {s['subtask']}")
        stops = 0
        for tick, path in frames_of(args.episode):
            r = robot.step(tick, path.read_bytes())  # the camera's JPEG bytes, as they are
            alarm = f"  alarm (S+ {r['s_plus']:.2f}, S- {r['s_minus']:.2f})" if r["alarm"] else ""
            print(f"t={tick / 5:5.1f} s  {r['action']:<15}{alarm}{'  rethought' if r['rethought'] else ''}")
            stops += r["action"] == "[STOP]"
            if stops == 3:
                break
        print(f"{robot.end()} steps recorded by the server")


if __name__ == "__main__":
    main()
