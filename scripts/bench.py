"""Throughput benchmark: the published way vs our default way, against a local OpenAI-compatible server.

    python scripts/bench.py                 # the target setting (~21 min on a 2-core box the first time)
    python scripts/bench.py --rss 1000      # + RSS start / peak / end over 1,000 episodes (the split reused)
    python scripts/bench.py --shortest 8 --skip-a   # a quick look at (b) only

One process, one invocation. It starts ``tests.support.mock_server`` (a subprocess on 127.0.0.1: fixed latency, default
200 ms from admission; a concurrency limit; answers from the heuristic stand-in decoding the request's images,
memoised by request body, the memo kept in a file beside the run folders), then runs TEA-AgriVLN on the same
synthetic episodes (the 30 shortest, by reference horizon, of a 60-episode split: 16 stay in flight, and (a) fits
the time budget) twice:

  (a) the published way: workers=1, the sequential step (decide -> classify -> rethink), mode=reference (the
      published horizon), every image PNG-encoded (the same urllib3 client as (b));
  (b) our default way: workers=16, the speculative step (classification concurrent with the decision),
      mode=online, the A2A frame's original JPEG bytes and JPEG overlays,
      max_concurrency=16 shared by all roles.

Both use the heuristic stand-in behind the server for all three roles, and the same warm segment cache (segments
are model compute; the warm-up that fills it is timed and printed apart). The server's answers are model compute
too: an untimed (b) run first fills its memo (printed apart; skipped when the memo file already holds them), so in
the timed (b) the server costs a hash per request, as a model server on another machine costs the client nothing;
(a) needs no warm-up (sequential: the stand-in's compute hides in the 200 ms on the idle core). Reply and
classification caches start empty for each run, so every model call reaches the server. Printed per run: wall
time, requests and request bytes (as the server counted them), logical model calls per episode, framework CPU ms
per step, cache hits, speculative classifications discarded; then whether SR / NE / ISR of every episode, and every
decision both runs made, are identical. Framework CPU = this process's CPU (getrusage, all threads) during the run,
minus the segmenter's own thread CPU (zero with the warm cache) and minus the writer threads' CPU (evidence images,
GT metrics; printed apart); the model's compute is in the server process (its CPU printed apart), the overlay
drawing of (b) in the draw pool's processes (printed apart).

(c) ``scripts/bench_hf.py`` (the hf backend, batched vs unbatched) runs when that file exists; its last line
``hf_batch_speedup=<x>`` is taken over, else ``nan``. The last line is machine-readable:

    speedup=<a wall / b wall> identical=<true|false> framework_ms_per_step=<b> bytes_ratio=<a bytes / b bytes> hf_batch_speedup=<x>
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
CONF = ROOT / "conf"
IDS: list[str] | None = None
POOL = 2


def log(msg: str) -> None:
    print(msg, flush=True)


# ----------------------------------------------------------------------------- set-up


def split_root(cache: Path, eps: int, seed: int) -> Path:
    from tea.data.synth import ensure_synthetic

    return ensure_synthetic(cache / "synthetic", episodes_per_scene=eps, seed=seed, workers=2)


def _warm_one(args):
    cache_dir, items = args
    from tea.segment.superpixel import SuperpixelSegmenter
    from tea.runtime.tea_executor import TEAExecutor
    from tea.core.types import Frame

    tea = TEAExecutor(SuperpixelSegmenter(), None, cache_dir=cache_dir)
    n = 0
    for k, p in items:
        n += not tea.segment(Frame.from_file(p, tick=k))[1]
    return n, tea.stats["segment_cpu_s"]


def select(root: Path, limit: int | None, shortest: int | None) -> list[str] | None:
    """Episode ids to run (None: all)."""
    if not limit and not shortest:
        return None
    from tea.data.a2a import load_dataset
    from tea.runtime.loop import reference_horizon

    eps = load_dataset(root).episodes
    if shortest:
        eps = sorted(eps, key=lambda e: (min(reference_horizon(e), e.last_frame_tick), e.episode_id))[:shortest]
    return sorted(e.episode_id for e in eps[:limit] if e)


def warm_segments(root: Path, cache: Path, procs: int, ids: list[str] | None = None) -> tuple[int, float, float]:
    """Segment every frame up to the reference horizon into the shared cache (processes); (computed, wall, cpu)."""
    from multiprocessing import get_context

    from tea.data.a2a import load_dataset
    from tea.runtime.loop import reference_horizon

    ds = load_dataset(root)
    jobs = [(str(cache), [(k, e.frames[k]) for k in range(min(reference_horizon(e), e.last_frame_tick) + 1)])
            for e in ds.episodes if ids is None or e.episode_id in ids]
    t0 = time.perf_counter()
    with get_context("spawn").Pool(max(1, procs)) as pool:
        res = pool.map(_warm_one, jobs, chunksize=1)
    return sum(r[0] for r in res), time.perf_counter() - t0, sum(r[1] for r in res)


def start_server(latency_ms: float, concurrency: int, memo: Path | None = None) -> tuple[subprocess.Popen, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-m", "tests.support.mock_server", "--latency-ms", str(latency_ms),
                          "--max-concurrency", str(concurrency), *(["--memo", str(memo)] if memo else [])],
                         stdout=subprocess.PIPE, text=True, env=env)
    line = p.stdout.readline().strip()
    if not line.startswith("listening "):
        p.kill()
        raise SystemExit(f"mock server did not start: {line!r}")
    return p, line.split(" ", 1)[1]


def server_stats(url: str) -> dict:
    import urllib.request

    with urllib.request.urlopen(url + "/stats", timeout=10) as r:
        return json.loads(r.read())


def save_server_memo(url: str) -> int:
    import urllib.request

    req = urllib.request.Request(url + "/memo/save", data=b"", method="POST")
    with urllib.request.urlopen(req, timeout=60) as r:
        return int(json.loads(r.read())["saved"])


# ----------------------------------------------------------------------------- one run

SETTINGS = {
    "a": ["workers=1", "tea.speculative=off", "tea.pool_workers=0", "mode=reference", "vlm.image_format=png", "vlm.original_bytes=false"],
    "b": ["workers={workers}", "tea.speculative=adaptive", "tea.pool_workers={pool}", "mode=online", "vlm.image_format=jpeg",
          "vlm.original_bytes=true", "vlm.max_concurrency={workers}"],
}


def make_cfg(root: Path, out: Path, cache_dir: Path, url: str, overrides: list[str]):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=[
            "dataset=a2a", f"dataset.root={root}", "vlm=vllm", f"vlm.base_url={url}", "vlm.model=mock",
            "vlm.name=heuristic@mock-server", "vlm.max_retries=8", f"out_dir={out}", f"name={out.name}",
            f"cache.dir={cache_dir}", "progress=false", "resume=false",
            *([f"dataset.ids=[{','.join(IDS)}]"] if IDS else []), *overrides])


def fresh_cache(bench: Path, tag: str, shared: Path) -> Path:
    """An empty cache root for one run whose segments/ is the shared warm segment cache."""
    c = bench / f"cache-{tag}"
    if c.exists():
        shutil.rmtree(c)
    c.mkdir(parents=True)
    (shared / "segments").mkdir(parents=True, exist_ok=True)
    os.symlink((shared / "segments").resolve(), c / "segments")
    return c


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run_setting(tag: str, root: Path, bench: Path, shared: Path, url: str, overrides: list[str], runner_hook=None):
    from tea.runtime.runner import Runner
    from tea.vlm.gate import reset_gates

    reset_gates()
    out = bench / f"run-{tag}"
    if out.exists():
        shutil.rmtree(out)
    cfg = make_cfg(root, out, fresh_cache(bench, tag, shared), url, overrides)
    runner = Runner(cfg)
    s0, c0, t0 = server_stats(url), cpu_s(), time.perf_counter()
    summary = runner.run() if runner_hook is None else runner_hook(runner)
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    s1 = server_stats(url)
    comp = runner.components
    model = comp.models["decider"]
    inner = getattr(model, "inner", model)
    tea = comp.tea
    seg_cpu = tea.stats["segment_cpu_s"]
    writer_cpu = runner.writer.stats["cpu_s"]
    steps = max(1, int(summary.get("agent_steps") or 0))
    return {
        "tag": tag, "out": out, "summary": summary, "wall_s": wall, "cpu_s": cpu, "segment_cpu_s": seg_cpu,
        "writer_cpu_s": writer_cpu, "steps": steps, "pool_cpu_s": tea.pool.stats["cpu_s"],
        "framework_ms_per_step": 1000.0 * (cpu - seg_cpu - writer_cpu) / steps,
        "framework_incl_writer_ms_per_step": 1000.0 * (cpu - seg_cpu) / steps,
        "requests": s1["requests"] - s0["requests"], "request_bytes": s1["request_bytes"] - s0["request_bytes"],
        "server_cpu_s": s1["process_cpu_s"] - s0["process_cpu_s"], "server_memo_hits": s1["memo_hits"] - s0["memo_hits"],
        "server_rejected": s1["rejected"] - s0["rejected"],
        "episodes": int(summary.get("count") or 0), "calls": int(summary.get("model_calls") or 0),
        "reply_cache": dict(getattr(model, "stats", {})), "segment_cache": tea.seg_cache.stats(),
        "classification_cache": tea.cls_cache.stats(), "speculative_discarded": summary.get("speculative_discarded", 0),
        "gate": inner.gate.stats() if hasattr(inner, "gate") else {}, "retries": inner.stats.get("retries", 0),
        "infra_errors": summary.get("infra_errors", 0),
    }


def describe(r: dict) -> str:
    s = r["summary"]
    eps = max(1, r["episodes"])
    return "\n".join([
        f"  wall {r['wall_s']:.1f} s   episodes {r['episodes']}   steps {r['steps']}   SR {s.get('SR')}  NE {s.get('NE')}  ISR {s.get('ISR')}",
        f"  requests {r['requests']} ({r['requests'] / eps:.1f}/episode)   request bytes {r['request_bytes'] / 1e6:.1f} MB "
        f"({r['request_bytes'] / max(1, r['requests']) / 1e3:.1f} kB/request)   logical calls/episode {r['calls'] / eps:.1f}",
        f"  speculative classifications discarded (rotations) {r['speculative_discarded']}   server 429s {r['server_rejected']}  "
        f"retries {r['retries']}  infra errors {r['infra_errors']}   max in flight {r['gate'].get('max_in_flight')}",
        f"  framework CPU {r['framework_ms_per_step']:.2f} ms/step (this process {r['cpu_s']:.1f} s - segmenter "
        f"{r['segment_cpu_s']:.1f} s - writer threads {r['writer_cpu_s']:.1f} s; incl. writer "
        f"{r['framework_incl_writer_ms_per_step']:.2f} ms/step)",
        f"  draw pool CPU {r['pool_cpu_s']:.1f} s ({1000 * r['pool_cpu_s'] / r['steps']:.2f} ms/step)   server process CPU "
        f"{r['server_cpu_s']:.1f} s",
        f"  cache hits: replies {r['reply_cache'].get('hits', 0)}/{r['reply_cache'].get('hits', 0) + r['reply_cache'].get('misses', 0)}"
        f"   segments {r['segment_cache']['hits']}/{r['segment_cache']['hits'] + r['segment_cache']['misses']}"
        f"   classifications {r['classification_cache']['hits']}/{r['classification_cache']['hits'] + r['classification_cache']['misses']}"
        f"   server memo {r['server_memo_hits']}/{r['requests']}",
    ])


# ----------------------------------------------------------------------------- comparing


def episode_results(out: Path) -> dict[str, dict]:
    res = {}
    for p in sorted(out.glob("*/evaluate.json")):
        d = json.loads(p.read_text())
        pred = json.loads((p.parent / "predict.json").read_text())
        res[p.parent.name] = {"SR": d.get("SR"), "NE": d.get("NE"), "ISR": d.get("ISR"),
                              "actions": {x["time"]: x["action"] for x in pred}}
    return res


def compare(a: Path, b: Path) -> tuple[bool, list[str]]:
    """Same episodes, same SR / NE / ISR, and the same action wherever both runs decided (b stops earlier)."""
    ra, rb = episode_results(a), episode_results(b)
    problems = []
    if set(ra) != set(rb):
        problems.append(f"episodes differ: {sorted(set(ra) ^ set(rb))}")
    for ep in sorted(set(ra) & set(rb)):
        x, y = ra[ep], rb[ep]
        for k in ("SR", "NE", "ISR"):
            if x[k] != y[k]:
                problems.append(f"{ep}: {k} {x[k]} != {y[k]}")
        for t, act in y["actions"].items():
            if t in x["actions"] and x["actions"][t] != act:
                problems.append(f"{ep} t={t}: action {x['actions'][t]} != {act}")
                break
    return not problems, problems


def raw_frame_bytes(root: Path, n: int = 40) -> tuple[float, float]:
    """Mean bytes of one raw frame: PNG-encoded (the published default) vs its original JPEG."""
    from tea.data.a2a import load_dataset

    ds = load_dataset(root)
    frames = [e.frame(k) for e in ds.episodes for k in sorted(e.frames)[::25]][:n]
    png = sum(len(f.encoded("png", original=False)[0]) for f in frames) / len(frames)
    jpg = sum(len(f.source) for f in frames) / len(frames)
    return png, jpg


def hf_speedup() -> str:
    script = ROOT / "scripts" / "bench_hf.py"
    if not script.exists():
        log("(c) scripts/bench_hf.py not found: hf_batch_speedup=nan")
        return "nan"
    log("(c) hf backend, batched vs unbatched: python scripts/bench_hf.py")
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=ROOT)
    tail = (p.stdout or "").strip().splitlines()
    for line in tail[-5:]:
        log("    " + line)
    last = tail[-1] if tail else ""
    for part in last.split():
        if part.startswith("hf_batch_speedup="):
            return part.split("=", 1)[1]
    log(f"    bench_hf.py gave no hf_batch_speedup (exit {p.returncode}): {(p.stderr or '')[-300:]}")
    return "nan"


# ----------------------------------------------------------------------------- RSS


def rss_mb() -> tuple[float, float]:
    cur = peak = 0.0
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            cur = int(line.split()[1]) / 1024
        elif line.startswith("VmHWM:"):
            peak = int(line.split()[1]) / 1024
    return cur, peak


def rss_run(n_episodes: int, root: Path, bench: Path, shared: Path, url: str, workers: int) -> None:
    """Run the (b) setting over the split again and again in ONE Runner until n_episodes are done. The reply cache
    is kept across passes (pass 1 asks the server, later passes are served by the disk cache), run folders are
    deleted after each pass; RSS is sampled every 0.5 s."""
    from tea.runtime.runner import Runner

    overrides = [o.format(workers=workers, pool=POOL) for o in SETTINGS["b"]]
    cfg = make_cfg(root, bench / "rss-0", fresh_cache(bench, "rss", shared), url, overrides)
    start, _ = rss_mb()
    samples = [start]
    stop = threading.Event()

    def sample():
        while not stop.wait(0.5):
            samples.append(rss_mb()[0])

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    runner = Runner(cfg)
    done = passes = 0
    after_first = None
    t0 = time.perf_counter()
    while done < n_episodes:
        runner.out = bench / f"rss-{passes}"
        s = runner.run()
        done += int(s.get("count") or 0)
        shutil.rmtree(runner.out, ignore_errors=True)
        passes += 1
        if after_first is None:
            after_first = rss_mb()[0]
    stop.set()
    th.join()
    end, hwm = rss_mb()
    log(f"RSS over {done} episodes ({passes} passes of the split, {time.perf_counter() - t0:.0f} s): start {start:.0f} MB, "
        f"after pass 1 {after_first:.0f} MB, peak {max(max(samples), hwm):.0f} MB, end {end:.0f} MB; "
        f"growth after pass 1 {end - after_first:+.0f} MB, from start {end - start:+.0f} MB")


# ----------------------------------------------------------------------------- server warm-up


def server_warm(root: Path, a, url: str, memo: Path, b_overrides: list[str]) -> None:
    """Fill the server's memo with (b)'s requests once (an untimed (b) run, like the segment warm-up): the
    stand-in's compute is model compute, which a real server does on its own machine, and on a 2-core box it would
    otherwise take the client's cores. (a) needs none: sequential, its server compute hides in the latency on the
    idle core. A marker beside the memo file records what was warmed; a warm memo skips this."""
    marker = memo.with_name(memo.name + ".warm.json")
    want = {"ids": IDS, "b": b_overrides}
    if memo.exists() and marker.exists():
        try:
            if json.loads(marker.read_text()) == want:
                log(f"server warm-up: skipped (memo {memo.name} already holds (b)'s replies)")
                return
        except ValueError:
            pass
    t0 = time.perf_counter()
    s0 = server_stats(url)
    r = run_setting("warm", root, a.bench_dir, a.cache, url, b_overrides)
    s1 = server_stats(url)
    n = save_server_memo(url)
    marker.write_text(json.dumps(want))
    shutil.rmtree(r["out"], ignore_errors=True)
    log(f"server warm-up: an untimed (b) run answered {s1['requests'] - s0['requests']} requests into the memo "
        f"({time.perf_counter() - t0:.0f} s wall, server CPU {s1['process_cpu_s'] - s0['process_cpu_s']:.0f} s; "
        f"{n} memo entries; skipped when warm)")


# ----------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes-per-scene", type=int, default=10, help="6 scenes: 10 -> a 60-episode split")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--latency-ms", type=float, default=200.0)
    ap.add_argument("--workers", type=int, default=16, help="(b): episodes in flight = max_concurrency")
    ap.add_argument("--server-concurrency", type=int, default=16, help="the server's own limit (queue beyond it)")
    ap.add_argument("--pool-workers", type=int, default=2, help="(b): tea.pool_workers (overlay drawing processes)")
    ap.add_argument("--warm-procs", type=int, default=2, help="processes for the segment warm-up")
    ap.add_argument("--bench-dir", type=Path, default=ROOT / ".cache" / "bench", help="run folders and per-run caches")
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("TEA_CACHE", ROOT / ".cache" / "tea")),
                    help="shared cache root: the synthetic split and the warm segments")
    ap.add_argument("--limit", type=int, default=None, help="only the first N episodes of the split (quick looks)")
    ap.add_argument("--shortest", type=int, default=30, metavar="N",
                    help="only the N shortest episodes (by reference horizon; 0: all), so (a) fits the time budget")
    ap.add_argument("--no-server-warm", action="store_true",
                    help="skip the server warm-up: (b) then pays the stand-in's compute on this machine's cores")
    ap.add_argument("--skip-a", action="store_true", help="only (b) (no speedup, no identity check)")
    ap.add_argument("--skip-hf", action="store_true")
    ap.add_argument("--rss", type=int, default=0, metavar="N", help="also measure RSS over N episodes")
    a = ap.parse_args(argv)

    import logging

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    t_all = time.perf_counter()
    log(f"machine: {os.cpu_count()} CPUs, python {sys.version.split()[0]}; latency {a.latency_ms:.0f} ms, "
        f"server concurrency {a.server_concurrency}, (b) workers {a.workers}")
    root = split_root(a.cache, a.episodes_per_scene, a.seed)
    global IDS, POOL
    IDS, POOL = select(root, a.limit, a.shortest), a.pool_workers
    n_computed, w_wall, w_cpu = warm_segments(root, a.cache, a.warm_procs, IDS)
    log(f"episodes: {'all' if IDS is None else len(IDS)} ({', '.join(IDS or [])})")
    log(f"split {root.name}; segment warm-up: {n_computed} frames segmented ({w_wall:.0f} s wall, {w_cpu:.0f} s CPU; "
        "0 when the cache was warm)")
    png, jpg = raw_frame_bytes(root)
    log(f"raw frame bytes: PNG {png / 1e3:.0f} kB vs original JPEG {jpg / 1e3:.0f} kB ({png / jpg:.1f}x smaller)")
    a.bench_dir.mkdir(parents=True, exist_ok=True)
    memo = a.bench_dir / f"server-memo-{root.name}.jsonl"
    server, url = start_server(a.latency_ms, a.server_concurrency, memo)
    try:
        runs = {}
        settings = {tag: [o.format(workers=a.workers, pool=a.pool_workers) for o in SETTINGS[tag]] for tag in SETTINGS}
        if not a.no_server_warm:
            server_warm(root, a, url, memo, settings["b"])
        for tag in (("b",) if a.skip_a else ("a", "b")):
            overrides = settings[tag]
            log(f"({tag}) {' '.join(overrides)}")
            r = runs[tag] = run_setting(tag, root, a.bench_dir, a.cache, url, overrides)
            log(describe(r))
            save_server_memo(url)
        if a.rss:
            rss_run(a.rss, root, a.bench_dir, a.cache, url, a.workers)
    finally:
        server.terminate()
        server.wait(10)
    b = runs["b"]
    if "a" in runs:
        ra = runs["a"]
        speedup = ra["wall_s"] / b["wall_s"]
        identical, problems = compare(ra["out"], b["out"])
        for p in problems[:10]:
            log(f"  differs: {p}")
        bytes_ratio = ra["request_bytes"] / max(1, b["request_bytes"])
        log(f"(b) vs (a): {speedup:.1f}x less wall time; {bytes_ratio:.1f}x fewer request bytes; calls/episode "
            f"{ra['calls'] / max(1, ra['episodes']):.1f} -> {b['calls'] / max(1, b['episodes']):.1f} logical, requests/episode "
            f"{ra['requests'] / max(1, ra['episodes']):.1f} -> {b['requests'] / max(1, b['episodes']):.1f}; identical={identical}")
    else:
        speedup, identical, bytes_ratio = math.nan, False, math.nan
    hf = "nan" if a.skip_hf else hf_speedup()
    log(f"total {time.perf_counter() - t_all:.0f} s")
    print(f"speedup={speedup:.2f} identical={'true' if identical else 'false'} "
          f"framework_ms_per_step={b['framework_ms_per_step']:.2f} bytes_ratio={bytes_ratio:.2f} hf_batch_speedup={hf}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
