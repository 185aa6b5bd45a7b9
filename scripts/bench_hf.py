"""The hf backend batched vs unbatched: a tiny random Qwen2.5-VL, N requests from M threads.

    python scripts/bench_hf.py                       # defaults: 48 requests, 8 threads, batch 8, CPU
    python scripts/bench_hf.py --device cuda --hidden 512 --layers 8 --requests 256 --threads 32

(a) unbatched: every thread calls ``HFChatModel.chat`` itself (preprocessing in the thread, one ``generate`` per
request under the generate lock); (b) batched: the same requests through the model's dynamic-batching scheduler
(``ScheduledChatModel``, batch ``--batch-size``), which is what a run's episodes use. Same weights, same requests
(a decider-like system prompt + one 640x360 frame + a question each), greedy decoding, a warm-up call first.
Prints requests/s of each, whether every reply is identical in both, and last ``hf_batch_speedup=<b/a>``
(requests/s ratio). The model is written to a temporary folder and deleted; nothing is downloaded.
"""

from __future__ import annotations

import argparse
import os
import queue
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

SYSTEM = ("You are an agricultural robot dog. Every step you see one camera image and choose one action: "
          "[FORWARD], [LEFT ROTATE], [RIGHT ROTATE] or [STOP].")


def requests(n: int, max_tokens: int):
    from tea.vlm.base import GenerationConfig, Message

    frames = [np.random.default_rng(s).integers(0, 256, (360, 640, 3), dtype=np.uint8) for s in range(8)]
    gen = GenerationConfig(max_tokens=max_tokens)
    return [([Message.text("system", SYSTEM),
              Message("user", [frames[i % len(frames)], f"Subtask NO.{i % 5 + 1} is doing. Request {i}: which action?"])],
             gen) for i in range(n)]


def drive(call, reqs, threads: int, inflight=None) -> tuple[float, list[str]]:
    """M threads take requests from one queue until it is empty; -> (wall seconds, reply texts in request order)."""
    q: queue.Queue = queue.Queue()
    for i, r in enumerate(reqs):
        q.put((i, r))
    out: list[str | None] = [None] * len(reqs)
    errors: list[BaseException] = []

    def worker():
        ctx = inflight.track() if inflight is not None else _null()
        with ctx:
            while True:
                try:
                    i, (msgs, gen) = q.get_nowait()
                except queue.Empty:
                    return
                try:
                    out[i] = call(msgs, gen).text
                except BaseException as e:  # report, do not hang the benchmark
                    errors.append(e)
                    return

    ts = [threading.Thread(target=worker) for _ in range(threads)]
    t0 = time.perf_counter()
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    wall = time.perf_counter() - t0
    if errors:
        raise errors[0]
    return wall, out  # type: ignore[return-value]


class _null:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--requests", type=int, default=48)
    ap.add_argument("--threads", type=int, default=8, help="callers in flight (episodes)")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--max-wait-ms", type=float, default=50.0)
    ap.add_argument("--max-tokens", type=int, default=32)
    ap.add_argument("--hidden", type=int, default=32, help="decoder width of the random model")
    ap.add_argument("--layers", type=int, default=2, help="decoder layers of the random model")
    ap.add_argument("--device", default="cpu", help="cpu | cuda | cuda:0 ...")
    ap.add_argument("--dtype", default="float32")
    a = ap.parse_args(argv)

    import torch

    from tea.core.batching import InFlight
    from tea.vlm.hf import HFChatModel
    from tea.vlm.scheduler import ScheduledChatModel
    from tea.vlm.standins.tiny import LARGE, MODEL_ID, NAME, SMALL, save_tiny_random_qwen

    with tempfile.TemporaryDirectory(prefix="tea-bench-hf-") as tmp:
        save_tiny_random_qwen(Path(tmp) / NAME, hidden=a.hidden, layers=a.layers)
        hf = HFChatModel(MODEL_ID, checkpoints_dir=tmp, dtype=a.dtype, device_map=a.device, batch_size=a.batch_size,
                         min_pixels=SMALL, max_pixels=LARGE)
        hf.load()
        reqs = requests(a.requests, a.max_tokens)
        hf.chat(*reqs[0])  # warm-up: first-call costs out of the timing
        print(f"hf backend, tiny random Qwen2.5-VL (hidden {a.hidden}, {a.layers} layers, {a.dtype}) on {a.device} "
              f"(torch {torch.__version__}, {torch.get_num_threads()} intra-op threads): {a.requests} requests from "
              f"{a.threads} threads, greedy, max_tokens {a.max_tokens}", flush=True)

        g0 = hf.stats["generate_calls"]
        wall_a, texts_a = drive(hf.chat, reqs, a.threads)
        gen_a = hf.stats["generate_calls"] - g0
        rps_a = a.requests / wall_a
        print(f"unbatched: {a.requests} requests in {wall_a:.2f} s = {rps_a:.2f} req/s ({gen_a} generate calls)",
              flush=True)

        inflight = InFlight()
        sched = ScheduledChatModel(hf, batch_size=a.batch_size, max_wait_ms=a.max_wait_ms, expected=inflight)
        g0 = hf.stats["generate_calls"]
        wall_b, texts_b = drive(sched.chat, reqs, a.threads, inflight)
        gen_b = hf.stats["generate_calls"] - g0
        rps_b = a.requests / wall_b
        st = sched.scheduler.stats
        sched.close()
        print(f"batched (batch {a.batch_size}, max_wait {a.max_wait_ms:g} ms): {a.requests} requests in "
              f"{wall_b:.2f} s = {rps_b:.2f} req/s ({gen_b} generate calls, mean batch {st.mean_batch:.2f}, "
              f"sizes {dict(sorted(st.sizes.items()))})", flush=True)
        same = texts_a == texts_b
        print(f"identical replies: {str(same).lower()}"
              + ("" if same else f" ({sum(x != y for x, y in zip(texts_a, texts_b))} of {a.requests} differ)"))
        print(f"hf_batch_speedup={rps_b / rps_a:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
