"""Regenerate docs/synthetic_contact_sheet.png: synthetic frames across scene classes and ground categories.

Rows: the six scene classes. Columns: episodes on the ground categories the scene uses, caught at the start,
mid-way and at the stop (the target landmark large and ahead). Usage:
    python scripts/make_contact_sheet.py [--out docs/synthetic_contact_sheet.png] [--seed 0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    import cv2

    from tea.data.synth.camera import Camera
    from tea.data.synth.generate import episode_rng
    from tea.data.synth.render import Renderer
    from tea.data.synth.trajectory import plan_trajectory
    from tea.data.synth.vocab import SCENE_GROUND_MIX
    from tea.data.synth.world import build_world
    from tea.core.types import GROUND_CATEGORIES, SCENES

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "synthetic_contact_sheet.png")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cols", type=int, default=4)
    a = ap.parse_args(argv)
    cam = Camera()
    tw, th = 400, 225
    phases = (0.0, 0.45, 1.0, 0.7)
    rows = []
    for scene in SCENES:
        mix = SCENE_GROUND_MIX[scene]
        grounds = [g for g, p in sorted(zip(GROUND_CATEGORIES, mix), key=lambda t: -t[1]) if p > 0]
        tiles = []
        for c in range(a.cols):
            ground = grounds[c % len(grounds)]
            rng = episode_rng(a.seed + 1000 + c, scene, 1)
            traj = plan_trajectory(rng, 2 + c % 3)
            world = build_world(rng, scene, ground, traj)
            t = traj.stop_time * phases[c % len(phases)]
            img, _ = Renderer(cam, world, texture_seed=a.seed).render(traj.pose_at(t))
            tile = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
            label = f"{scene} | {ground} | t={t:.1f}s"
            if phases[c % len(phases)] == 1.0:
                target = world.landmarks[-1].phrase
                label += f" | stop: {target}"
            cv2.rectangle(tile, (0, 0), (tw, 20), (0, 0, 0), -1)
            cv2.putText(tile, label, (5, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(tile)
        rows.append(np.hstack(tiles))
    sheet = np.vstack(rows)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(a.out), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {a.out} ({sheet.shape[1]}x{sheet.shape[0]}, {a.out.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
