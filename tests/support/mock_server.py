"""A local OpenAI-compatible chat server for benchmarks and tests (a fake, selected by pointing a backend at it).

It simulates a model service: every request is admitted under a concurrency limit (``max_concurrency``; beyond it
a request waits in a queue, or with ``overload="reject"`` is answered 429 with ``Retry-After``), answered after a
fixed latency counted from admission (default 200 ms), and its reply comes from the rule-based heuristic stand-in
(``tea.vlm.standins.heuristic``) run on the request's decoded images. Replies are memoised by the request body's bytes
(sha1): a repeated request costs the server a hash, not a JSON parse, image decodes and the stand-in's compute, so a
benchmark whose memo was filled beforehand measures the client, as against a model server on another machine. The
memo can be kept in a JSONL file (``--memo FILE``: loaded at start, written by ``POST /memo/save``).
``reject_first=N`` answers the first N requests 429, to test shared backoff.

    python -m tests.support.mock_server --port 0 --latency-ms 200 --max-concurrency 16 [--memo FILE]
    # prints "listening http://127.0.0.1:PORT/v1", then serves until killed; GET /stats gives its counters

Only for 127.0.0.1: there is no authentication and no limit on body size beyond what the OS gives.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import json
import resource
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, Callable

import numpy as np

OVERLOAD = ("queue", "reject")


def heuristic_model():
    """The stand-in as the default config builds it (conf/vlm/heuristic.yaml), else with its own defaults."""
    from tea.vlm.standins.heuristic import HeuristicVLM

    conf = Path(__file__).resolve().parents[2] / "conf" / "vlm" / "heuristic.yaml"
    if conf.exists():
        from hydra.utils import instantiate
        from omegaconf import OmegaConf

        return instantiate(OmegaConf.load(conf), _convert_="all")
    return HeuristicVLM()


def decode_messages(body: dict[str, Any]) -> list:
    """OpenAI chat messages -> tea Messages with decoded BGR arrays."""
    import cv2

    from tea.vlm.base import Message

    out = []
    for m in body.get("messages", []):
        role = str(m.get("role", "user"))
        content = m.get("content", "")
        parts: list = []
        for p in [content] if isinstance(content, str) else content or []:
            if isinstance(p, str):
                parts.append(p)
            elif p.get("type") == "text":
                parts.append(str(p.get("text", "")))
            elif p.get("type") == "image_url":
                url = p["image_url"]["url"]
                data = base64.b64decode(url.split(",", 1)[1])
                img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
                if img is None:
                    raise ValueError("an image part does not decode")
                parts.append(img)
            else:
                raise ValueError(f"unknown content part type {p.get('type')!r}")
        out.append(Message(role, parts))
    return out


class MockServer:
    """The server object; ``start()`` serves from a background thread and returns the base URL."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        latency_s: float = 0.2,
        max_concurrency: int = 16,
        overload: str = "queue",
        reject_first: int = 0,
        retry_after_s: float = 0.05,
        answer: Callable[[list], str] | None = None,
        memo_path: str | Path | None = None,
    ):
        if overload not in OVERLOAD:
            raise ValueError(f"overload must be one of {OVERLOAD}, got {overload!r}")
        self.latency_s = float(latency_s)
        self.max_concurrency = max(1, int(max_concurrency))
        self.overload = overload
        self.retry_after_s = float(retry_after_s)
        self._answer = answer
        self._model = None
        self._memo: dict[str, tuple[str, str]] = {}  # body sha1 -> (reply text, model name)
        self.memo_path = Path(memo_path) if memo_path else None
        if self.memo_path is not None and self.memo_path.exists():
            self._memo.update(load_memo(self.memo_path))
        self._lock = threading.Lock()
        self._slots = threading.Semaphore(self.max_concurrency)
        self._reject_left = int(reject_first)
        self.stats: dict[str, Any] = {"requests": 0, "request_bytes": 0, "rejected": 0, "in_flight": 0,
                                      "max_in_flight": 0, "memo_hits": 0, "answer_s": 0.0, "image_bytes": 0,
                                      "images": 0}
        self.admitted_at: list[float] = []  # time.monotonic() of every admission / 429 (tests check the pacing)
        self.rejected_at: list[float] = []
        self.httpd = ThreadingHTTPServer((host, int(port)), self._handler())
        self.httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def base_url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/v1"

    def start(self) -> str:
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="mock-server", daemon=True)
        self._thread.start()
        return self.base_url

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            s = dict(self.stats)
        r = resource.getrusage(resource.RUSAGE_SELF)
        s["process_cpu_s"] = r.ru_utime + r.ru_stime
        return s

    # ------------------------------------------------------------------ answering

    def save_memo(self) -> int:
        """Write the memo to ``memo_path`` (atomically); the number of entries."""
        if self.memo_path is None:
            raise ValueError("this server has no memo file (--memo)")
        from tea.core.jsonio import atomic_write_text

        with self._lock:
            items = list(self._memo.items())
        atomic_write_text(self.memo_path, "".join(
            json.dumps({"key": k, "text": text, "model": model}) + "\n" for k, (text, model) in items))
        return len(items)

    def answer(self, raw: bytes, key: str) -> tuple[str, str]:
        """(reply text, model name) for a request body whose sha1 is ``key``; a body seen before costs nothing
        more (no JSON parse, no image decode, no stand-in)."""
        with self._lock:
            hit = self._memo.get(key)
            if hit is not None:
                self.stats["memo_hits"] += 1
        if hit is not None:
            return hit
        body = json.loads(raw)
        messages = decode_messages(body)
        with self._lock:
            self.stats["images"] += sum(1 for m in messages for p in m.content if not isinstance(p, str))
        t0 = time.perf_counter()
        if self._answer is not None:
            text = self._answer(messages)
        else:
            if self._model is None:
                with self._lock:
                    if self._model is None:
                        self._model = heuristic_model()
            text = self._model.chat(messages).text
        out = (text, str(body.get("model", "mock")))
        with self._lock:
            self._memo[key] = out
            self.stats["answer_s"] += time.perf_counter() - t0
        return out

    def _admit(self) -> bool:
        """True: admitted (a slot is held). False: rejected with 429."""
        with self._lock:
            self.stats["requests"] += 1
            if self._reject_left > 0 or (self.overload == "reject" and self.stats["in_flight"] >= self.max_concurrency):
                self._reject_left = max(0, self._reject_left - 1)
                self.stats["rejected"] += 1
                self.rejected_at.append(time.monotonic())
                return False
        self._slots.acquire()
        with self._lock:
            self.admitted_at.append(time.monotonic())
            self.stats["in_flight"] += 1
            self.stats["max_in_flight"] = max(self.stats["max_in_flight"], self.stats["in_flight"])
        return True

    def _leave(self) -> None:
        with self._lock:
            self.stats["in_flight"] -= 1
        self._slots.release()

    def _handler(self):
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"  # keep-alive, as a real server
            # TCP_NODELAY, as uvicorn (vLLM) sets it: else the reply's body waits for the ACK of its headers, and the
            # client's delayed ACK adds ~40 ms to every request
            disable_nagle_algorithm = True

            def log_message(self, fmt, *args):  # quiet
                pass

            def _send(self, code: int, obj: Any, headers: dict[str, str] | None = None) -> None:
                data = json.dumps(obj).encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                for k, v in (headers or {}).items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)

            def do_GET(self):
                if self.path.rstrip("/").endswith("/stats"):
                    self._send(200, server.snapshot())
                elif self.path.rstrip("/").endswith("/models"):
                    self._send(200, {"object": "list", "data": [{"id": "mock", "object": "model"}]})
                else:
                    self._send(404, {"error": {"message": f"no route {self.path}"}})

            def do_POST(self):
                n = int(self.headers.get("Content-Length") or 0)
                raw = self.rfile.read(n)
                if self.path.rstrip("/").endswith("/memo/save"):
                    try:
                        self._send(200, {"saved": server.save_memo()})
                    except (OSError, ValueError) as e:
                        self._send(400, {"error": {"message": str(e)}})
                    return
                with server._lock:
                    server.stats["request_bytes"] += len(raw)
                if not self.path.rstrip("/").endswith("/chat/completions"):
                    self._send(404, {"error": {"message": f"no route {self.path}"}})
                    return
                if not server._admit():
                    self._send(429, {"error": {"message": "server busy", "type": "rate_limit"}},
                               {"Retry-After": f"{server.retry_after_s:.3f}"})
                    return
                t0 = time.monotonic()
                try:
                    key = hashlib.sha1(raw).hexdigest()
                    text, model = server.answer(raw, key)
                    left = server.latency_s - (time.monotonic() - t0)
                    if left > 0:
                        time.sleep(left)
                    code, reply = 200, {
                        "id": "mock-" + key[:12], "object": "chat.completion",
                        "created": int(time.time()), "model": model,
                        "choices": [{"index": 0, "finish_reason": "stop",
                                     "message": {"role": "assistant", "content": text}}],
                        "usage": {"prompt_tokens": len(raw) // 4, "completion_tokens": len(text.split()),
                                  "total_tokens": len(raw) // 4 + len(text.split())},
                    }
                except Exception as e:  # a request we cannot read is the client's fault: 400, never a hang
                    code, reply = 400, {"error": {"message": f"{type(e).__name__}: {e}"}}
                finally:
                    # the slot is freed before the reply goes out: a client holding its reply may send the next
                    # request at once, and this one must no longer count (else in_flight reads limit + 1 under load)
                    server._leave()
                self._send(code, reply)

        return Handler


def load_memo(path: Path) -> dict[str, tuple[str, str]]:
    """A memo file (JSONL of {key, text, model}) -> dict; a damaged line stops with the file and line named."""
    memo = {}
    with open(path) as f:
        for i, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
                memo[str(d["key"])] = (str(d["text"]), str(d.get("model", "mock")))
            except (ValueError, KeyError, TypeError) as e:
                raise ValueError(f"{path}:{i}: not a memo record ({e})") from None
    return memo


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.support.mock_server", description=__doc__.split("\n\n")[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0, help="0: any free port (printed)")
    ap.add_argument("--latency-ms", type=float, default=200.0)
    ap.add_argument("--max-concurrency", type=int, default=16)
    ap.add_argument("--overload", choices=OVERLOAD, default="queue")
    ap.add_argument("--reject-first", type=int, default=0)
    ap.add_argument("--memo", type=Path, default=None, help="JSONL memo file: loaded at start, POST /memo/save writes it")
    a = ap.parse_args(argv)
    s = MockServer(a.host, a.port, a.latency_ms / 1000.0, a.max_concurrency, a.overload, a.reject_first,
                   memo_path=a.memo)
    print(f"listening {s.base_url}", flush=True)
    try:
        s.httpd.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
