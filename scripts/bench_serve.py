"""What the network adds per step: the same episodes through tea-serve (loopback websocket, msgpack, 640x360 JPEG
frames) and through the in-process agent, with 1 and 8 concurrent sessions (stand-in models).

    python scripts/bench_serve.py [--episodes 8] [--experiment agrivln] [--sessions 1,8]

For each (episode, tick) the added time is the client's round trip minus the in-process ``agent.act`` time of the
same step (both with a warm reply cache, so both do the same work); prints p50 / p95 / p99 of it per session
count, and the last line as key=value pairs.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hydra import compose, initialize_config_dir  # noqa: E402

from tea.core.types import Frame  # noqa: E402
from tea.data.a2a import load_dataset  # noqa: E402
from tea.data.synth import ensure_synthetic  # noqa: E402
from tea.runtime.build import build_agent, Components  # noqa: E402
from tea.serve.client import PolicyClient  # noqa: E402
from tea.serve.policy import run_config  # noqa: E402

CONF = Path(__file__).resolve().parent.parent / "conf"


def cfg_for(split: Path, work: Path, experiment: str, name: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="serve", overrides=[
            "dataset=a2a", f"dataset.root={split}", f"out_dir={work / name}", f"name={name}", f"experiment={experiment}",
            f"cache.dir={work / 'cache'}", "progress=false", "serve.port=0", "serve.max_sessions=16"])


def in_process(cfg, episodes, sessions: int) -> dict:
    agent = build_agent(run_config(cfg), Components(run_config(cfg)))

    def one(ep):
        st, out = agent.reset(ep), {}
        for k in sorted(ep.frames)[: ep.label_stop_tick + 3]:
            f = Frame.from_file(ep.frames[k], tick=k)
            t0 = time.perf_counter()
            agent.act(st, k, f)
            out[(ep.episode_id, k)] = time.perf_counter() - t0
        return out

    with ThreadPoolExecutor(sessions) as pool:
        return {k: v for d in pool.map(one, episodes) for k, v in d.items()}


def served(url: str, episodes, sessions: int) -> dict:
    def one(ep):
        out = {}
        with PolicyClient(url) as c:
            c.start(ep.episode_id, ep.instruction)
            for k in sorted(ep.frames)[: ep.label_stop_tick + 3]:
                data = ep.frames[k].read_bytes()
                t0 = time.perf_counter()
                c.step(k, data)
                out[(ep.episode_id, k)] = time.perf_counter() - t0
            c.end()
        return out

    with ThreadPoolExecutor(sessions) as pool:
        return {k: v for d in pool.map(one, episodes) for k, v in d.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--experiment", default="agrivln")
    ap.add_argument("--sessions", default="1,8")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-serve-"))
    try:
        per_scene = max(1, -(-args.episodes // 6))
        split = ensure_synthetic(work / "split", episodes_per_scene=per_scene, seed=11)
        episodes = load_dataset(split).episodes[: args.episodes]
        cfg = cfg_for(split, work, args.experiment, "served")
        in_process(cfg, episodes, 1)  # warm the reply cache: both sides then do the same work
        # the server in its own process, as a robot would meet it (tea-serve)
        server = subprocess.Popen([sys.executable, "-c", "from tea.serve.app import cli; cli()",
                                   "dataset=a2a", f"dataset.root={split}", f"out_dir={work / 'served'}", "name=served",
                                   f"experiment={args.experiment}", f"cache.dir={work / 'cache'}", "progress=false",
                                   "serve.port=0", "serve.max_sessions=16"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ))
        info = work / "served" / "serve.json"
        t0 = time.monotonic()
        while not info.is_file():
            if server.poll() is not None or time.monotonic() - t0 > 300:
                raise SystemExit("tea-serve did not start")
            time.sleep(0.1)
        url = json.loads(info.read_text())["url"]
        line = {}
        for n in (int(x) for x in args.sessions.split(",")):
            base = in_process(cfg, episodes, n)
            net = served(url, episodes, n)
            added = np.array([net[k] - base[k] for k in net if k in base]) * 1000.0
            p50, p95, p99 = np.percentile(added, [50, 95, 99])
            print(f"{n} session(s), {len(added)} steps: added per step p50 {p50:.2f} ms, p95 {p95:.2f} ms, "
                  f"p99 {p99:.2f} ms (in-process act median {np.median(list(base.values())) * 1000:.2f} ms)")
            line |= {f"p50_{n}": round(p50, 2), f"p95_{n}": round(p95, 2), f"p99_{n}": round(p99, 2)}
        server.terminate()
        server.wait(60)
        print(" ".join(f"{k}={v}" for k, v in line.items()))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
