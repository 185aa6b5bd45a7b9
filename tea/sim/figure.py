"""Top-down map of one closed-loop episode: ground classes, blocking object footprints, the labelled path,
the robot's path and final footprint, collisions and alarms, the 2 m goal circle."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from tea.data.synth.vocab import GROUND_CLASSES

# ground class colours (RGB 0-1) for the map
_GROUND_RGB = {"paved_road": (0.72, 0.72, 0.72), "dirt": (0.74, 0.62, 0.46), "meadow": (0.62, 0.80, 0.52),
               "sparse_plant": (0.70, 0.72, 0.50), "water": (0.45, 0.65, 0.90)}


def render_topdown(sim, traj: Mapping[str, Any], m: Mapping[str, Any], path: Path | str, margin: float = 3.0) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    w = sim.scene.world
    gt = np.asarray(traj["gt_path"], float)
    poses = np.asarray(traj["poses"], float)
    pts = np.vstack([gt, poses[:, :2]])
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    # ground grid crop
    j0, i0 = (np.floor((lo - np.array(w.origin)) / w.cell)).astype(int)
    j1, i1 = (np.ceil((hi - np.array(w.origin)) / w.cell)).astype(int)
    gh, gw = w.labels.shape
    i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, gh), min(j1, gw)
    lut = np.array([_GROUND_RGB.get(c, (0.5, 0.5, 0.5)) for c in GROUND_CLASSES])
    img = lut[w.labels[i0:i1, j0:j1]]
    ext = (w.origin[0] + j0 * w.cell, w.origin[0] + j1 * w.cell, w.origin[1] + i0 * w.cell, w.origin[1] + i1 * w.cell)

    fig, ax = plt.subplots(figsize=(6.4, 6.4), dpi=100)
    ax.imshow(img, origin="lower", extent=ext, interpolation="nearest")
    for o in sim.cmap.obstacles:
        if np.all(o.centre >= lo - o.radius) and np.all(o.centre <= hi + o.radius):
            ax.add_patch(Polygon(o.poly, closed=True, fc=(0.45, 0.1, 0.1, 0.55), ec=(0.3, 0.05, 0.05), lw=0.4))
    for lm in w.landmarks:
        ax.annotate(lm.phrase.removeprefix("the "), lm.position, fontsize=6, ha="center", va="bottom",
                    xytext=(0, 6), textcoords="offset points")
    ax.plot(gt[:, 0], gt[:, 1], "k--", lw=1.2, label="labelled path")
    ax.plot(poses[:, 0], poses[:, 1], "-", color="tab:blue", lw=1.6, label="robot")
    ax.add_patch(Circle(traj["goal"], sim.cfg.success_distance, fill=False, ec="green", lw=1.0, ls=":"))
    ax.plot(*traj["goal"], marker="*", color="green", ms=12, ls="none", label="goal (2 m circle)")
    ax.plot(*traj["start"][:2], marker="o", color="black", ms=5, ls="none", label="start")
    ax.add_patch(Polygon(sim.fp.corners(tuple(poses[-1])), closed=True, fill=False, ec="tab:blue", lw=1.2))
    steps = traj["steps"]
    hits = np.array([s["pose"][:2] for s in steps if s["blocked"]]).reshape(-1, 2)
    if len(hits):
        ax.plot(hits[:, 0], hits[:, 1], "x", color="red", ms=8, mew=2, ls="none", label="collision")
    al = np.array([s["pose"][:2] for s in steps if s.get("tea") and s["tea"].get("alarm")]).reshape(-1, 2)
    if len(al):
        ax.plot(al[:, 0], al[:, 1], "^", color="orange", ms=6, ls="none", label="alarm")
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), aspect="equal", xlabel="x (m)", ylabel="y (m)")
    ax.set_title(f"{traj['episode_id']}: SR {m['SR']}  NE {m['NE']:.2f} m  SPL {m['SPL']:.2f}  "
                 f"collisions {m['collisions']}  end {m['end']}", fontsize=9)
    ax.legend(fontsize=7, loc="best", framealpha=0.8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
