"""Client CPU per request of the OpenAI-compatible backend against the test server (tests/support/mock_server.py).

    python scripts/bench_transport.py [--url http://127.0.0.1:PORT/v1] [--n 400] [--module PATH] [--transport http]

Sends ``--n`` identical decider-sized requests (a system prompt and one 640x360 JPEG frame, sent as its own bytes)
one after another and prints this process's CPU (user + system, the server excluded) per request, in microseconds,
as its last line: ``{"cpu_us_per_request": ..., "wall_us_per_request": ...}``. Without ``--url`` it starts a test
server with no latency. ``--module`` loads ``OpenAIChatModel`` from another file (an older backend, for an A/B:
alternate runs of both and compare medians).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url")
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--module", type=Path, help="a file defining OpenAIChatModel (default: tea.vlm.openai_backend)")
    a = ap.parse_args(argv)

    import cv2
    import numpy as np

    from tea.core.types import Frame
    from tea.vlm.base import Message

    if a.module:
        spec = importlib.util.spec_from_file_location("backend_under_test", a.module)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    else:
        import tea.vlm.openai_backend as mod
    server = None
    url = a.url
    if url is None:
        server = subprocess.Popen([sys.executable, "-m", "tests.support.mock_server", "--latency-ms", "0"],
                                  stdout=subprocess.PIPE, text=True, cwd=ROOT)
        url = server.stdout.readline().split()[-1]
    try:
        img = cv2.GaussianBlur(np.random.default_rng(0).integers(0, 256, (360, 640, 3), dtype=np.uint8), (5, 5), 0)
        jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
        frame = Frame(source=jpg, source_format="jpeg")
        msgs = [Message.text("system", "You are a robot in a field. " * 60), Message("user", ["Where now?", frame])]
        m = mod.OpenAIChatModel("mock", base_url=url, api_key_env=None, image_format="jpeg")
        for _ in range(30):  # warm: connections open, the server's memo holds the reply
            m.chat(msgs)
        c0, w0 = _cpu(), time.perf_counter()
        for _ in range(a.n):
            m.chat(msgs)
        cpu, wall = _cpu() - c0, time.perf_counter() - w0
    finally:
        if server is not None:
            server.kill()
            server.wait()
    print(json.dumps({"cpu_us_per_request": round(1e6 * cpu / a.n, 1), "wall_us_per_request": round(1e6 * wall / a.n, 1),
                      "n": a.n, "module": str(a.module or "tea.vlm.openai_backend")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
