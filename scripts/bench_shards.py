"""One split run in one process, then as N shards on a SLURM cluster (``hydra/launcher=tea_slurm shards=N``),
both against the OpenAI-compatible test server (``tests.support.mock_server``); prints both wall times and whether
the merged summary equals the single process's.

    eval "$(scripts/ci_slurm.sh start)"
    python scripts/bench_shards.py --split /tmp/a2a-synth --shards 4 --workers 8 [--latency-ms 200] [OVERRIDE ...]

OVERRIDEs go to both runs (e.g. ``tea.speculative=off``: with speculative classification on, whether a
speculative request is made depends on thread timing, so ``model_calls`` and ``speculative_discarded`` may
differ between two runs of the same split while every episode's result is the same).

Each run gets an empty cache folder and a fresh server (the server memoises replies), so neither run profits
from the other. The SLURM jobs take one CPU each (``hydra.launcher.cpus_per_task=1``, no GPU).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def start_server(latency_ms: float, concurrency: int) -> tuple[subprocess.Popen, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-m", "tests.support.mock_server", "--port", "0", "--latency-ms",
                          str(latency_ms), "--max-concurrency", str(concurrency)], stdout=subprocess.PIPE, text=True,
                         env=env, cwd=ROOT)
    line = p.stdout.readline().strip()
    if not line.startswith("listening "):
        p.kill()
        raise SystemExit(f"mock server did not start: {line!r}")
    return p, line.split(" ", 1)[1]


def timed_run(args: list[str]) -> float:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "run.py", *args], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"run.py {' '.join(args)} exited {p.returncode}:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", required=True, help="an A2A-format split (e.g. from tea-synth)")
    ap.add_argument("--shards", type=int, default=4)
    ap.add_argument("--workers", type=int, default=8, help="episodes in flight per process")
    ap.add_argument("--latency-ms", type=float, default=200.0, help="the test server's latency per request")
    ap.add_argument("--out", help="where the runs go (default: a new temp folder)")
    ap.add_argument("--skip-single", action="store_true", help="only the sharded run")
    ap.add_argument("overrides", nargs="*", help="run.py overrides for both runs")
    a = ap.parse_args()
    out = Path(a.out or tempfile.mkdtemp(prefix="tea-bench-shards-"))
    common = ["dataset=a2a", f"dataset.root={Path(a.split).resolve()}", "vlm=vllm", "vlm.model=mock",
              "vlm.name=heuristic@mock-server", "vlm.max_retries=8", f"workers={a.workers}", "progress=false",
              *a.overrides]
    walls = {}
    for kind in ("single", "sharded"):
        if kind == "single" and a.skip_single:
            continue
        server, url = start_server(a.latency_ms, 4 * a.workers * a.shards)
        try:
            args = [*common, f"vlm.base_url={url}", f"cache.dir={out / kind / 'cache'}"]
            if kind == "single":
                walls[kind] = timed_run([*args, f"hydra.run.dir={out / kind / 'run'}"])
            else:
                walls[kind] = timed_run(["-m", "hydra/launcher=tea_slurm", "hydra.launcher.gpus_per_node=0",
                                         "hydra.launcher.mem_gb=null", "hydra.launcher.cpus_per_task=1",
                                         *args, f"hydra.sweep.dir={out / kind / 'sweep'}", f"shards={a.shards}"])
        finally:
            server.terminate()
            server.wait(30)
        print(f"{kind}: {walls[kind]:.1f} s", flush=True)
    merged = [p.parent for p in (out / "sharded" / "sweep").glob("*/run.json") if
              json.loads(p.read_text()).get("merged_from")]
    if len(merged) != 1:
        raise SystemExit(f"expected one merged folder under {out / 'sharded' / 'sweep'}, found {merged}")
    m = json.loads((merged[0] / "summary.json").read_text())
    print(f"merged: {m['count']} episodes, {m.get('missing', 0)} missing, SR {m['SR']:.4f} NE {m['NE']:.4f} "
          f"ISR {m['ISR']:.4f}, {m.get('model_calls')} model calls -> {merged[0]}")
    if not a.skip_single:
        s = json.loads((out / "single" / "run" / "summary.json").read_text())
        print(f"single: {s['count']} episodes, SR {s['SR']:.4f} NE {s['NE']:.4f} ISR {s['ISR']:.4f}, "
              f"{s.get('model_calls')} model calls")
        print(f"merged_equals_single={m == s}")
        if m != s:
            print("differing keys: " + ", ".join(sorted(k for k in set(m) | set(s) if m.get(k) != s.get(k))))
        print(f"shard_speedup={walls['single'] / walls['sharded']:.2f}")
        return 0 if m == s else 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
