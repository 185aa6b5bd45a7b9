"""Closed-loop step cost vs an open-loop frame decode (ms, medians), on one synthetic episode.

    python scripts/bench_sim.py [--split DIR] [--episode farm_1] [--steps 150]

A step = render the frame at the pose (the generator's renderer), JPEG round trip (what the agent sees, as
``sim.agent_jpeg``), and ``step(action)`` (swept collision test + pose update); the actions are the closed-loop
oracle's replay. The yardstick: ``cv2.imdecode`` of the episode's A2A JPEG frames (bytes already in memory) and
``cv2.imread`` (the open loop's ``Episode.load_frame``, file read included). Run it under farm-bench for the
whole-process figure; the per-step medians are printed.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np


def main() -> None:
    import cv2

    from tea.data.a2a import load_dataset
    from tea.sim.oracle import motion_schedule
    from tea.sim.scene import load_scene
    from tea.sim.simulator import Simulator, jpeg_round_trip

    ap = argparse.ArgumentParser()
    ap.add_argument("--split", default=None, help="synthetic split (default: the default config's, generated)")
    ap.add_argument("--episode", default="farm_1")
    ap.add_argument("--steps", type=int, default=150)
    a = ap.parse_args()
    if a.split is None:
        from tea.data.synth import ensure_synthetic

        a.split = ensure_synthetic(".cache/tea/synthetic", 2, 0)
    ep = load_dataset(Path(a.split), ids=[a.episode]).episodes[0]
    t0 = time.perf_counter()
    sim = Simulator(load_scene(ep))
    sim.renderer  # noqa: B018 (build it now: set-up, not per step)
    setup = time.perf_counter() - t0
    sched = motion_schedule(ep.labels)
    render, jpeg, step, total, total_cpu = [], [], [], [], []
    for k in range(a.steps):
        if sim.done:
            sim.reset()
        act = sched[sim.tick] if sim.tick < len(sched) else "[LEFT ROTATE]"
        c1 = time.process_time()
        t1 = time.perf_counter()
        img, _ = sim.render_at(sim.pose)
        t2 = time.perf_counter()
        jpeg_round_trip(img, sim.scene.jpeg_quality)
        t3 = time.perf_counter()
        sim.step(act)
        t4 = time.perf_counter()
        total_cpu.append(time.process_time() - c1)
        render.append(t2 - t1), jpeg.append(t3 - t2), step.append(t4 - t3), total.append(t4 - t1)
    blobs = [np.frombuffer(p.read_bytes(), np.uint8) for _, p in sorted(ep.frames.items())]
    dec, dec_cpu, rd = [], [], []
    for k in range(a.steps):
        b = blobs[k % len(blobs)]
        c1 = time.process_time()
        t1 = time.perf_counter()
        cv2.imdecode(b, cv2.IMREAD_COLOR)
        t2 = time.perf_counter()
        dec_cpu.append(time.process_time() - c1)
        ep.load_frame(sorted(ep.frames)[k % len(blobs)])
        t3 = time.perf_counter()
        dec.append(t2 - t1), rd.append(t3 - t2)
    ms = lambda v: 1000 * statistics.median(v)  # noqa: E731
    print(f"episode {ep.episode_id}: world + renderer set-up {setup:.2f} s; {a.steps} steps")
    print(f"closed-loop step  {ms(total):6.2f} ms  (render {ms(render):.2f}, jpeg round trip {ms(jpeg):.2f}, "
          f"collision + move {ms(step):.2f})")
    print(f"open-loop frame   {ms(dec):6.2f} ms cv2.imdecode  /  {ms(rd):.2f} ms Episode.load_frame (cv2.imread)")
    print(f"ratio step / imdecode: {ms(total) / ms(dec):.2f} wall; CPU time (all threads) "
          f"{ms(total_cpu):.2f} ms vs {ms(dec_cpu):.2f} ms = {ms(total_cpu) / ms(dec_cpu):.2f}")


if __name__ == "__main__":
    main()
