"""Stop means stop (issue 22): Ctrl-C or SIGTERM while a request stalls ends a ``python run.py`` within seconds
with 130 / 143, the finished episodes kept, the summary marked interrupted, no temp folder left; a second Ctrl-C
exits at once without a traceback; a rerun resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def tiny(tmp_path):
    from tests.conftest import make_episode

    make_episode(tmp_path / "tiny", "farm_1")
    make_episode(tmp_path / "tiny", "farm_2", instruction="Walk to the blue door.")
    return tmp_path / "tiny"


class StallServer:
    """An OpenAI-compatible server that lists its model, then never answers a chat request."""

    def __init__(self):
        self.posts = threading.Event()
        self.release = threading.Event()
        srv = self

        class H(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                body = json.dumps({"object": "list", "data": [{"id": "stall", "object": "model"}]}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_POST(self):
                self.rfile.read(int(self.headers.get("content-length", 0)))
                srv.posts.set()
                srv.release.wait(120)  # the reply never comes while the test runs

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.release.set()
        self.httpd.shutdown()
        self.httpd.server_close()


def start(tmp_path, tiny, *overrides, env=None):
    env = {**os.environ, "PYTHONPATH": str(REPO), "TEA_CACHE": str(tmp_path / "cache"), **(env or {})}
    cmd = [sys.executable, str(REPO / "run.py"), "dataset=a2a", f"dataset.root={tiny}", "experiment=agrivln",
           "cache.enabled=false", "name=stop", "progress=false", *overrides]
    # SIGINT back to its default: a suite started in the background (nohup, `&`) passes it on ignored
    return subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def wait_for(cond, timeout=120.0):
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, "the run never reached the stall"
        time.sleep(0.05)


def stop(p, sig) -> tuple[int, float, str]:
    t0 = time.monotonic()
    p.send_signal(sig)
    out, err = p.communicate(timeout=180)
    return p.returncode, time.monotonic() - t0, out + err


def check_folder(out: Path, count: int) -> dict:
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["count"] == count
    assert not list(out.glob(".*tmp*")), list(out.iterdir())  # no temp folder (nor atomic-write temp) left
    return s


def test_sigint_during_a_stalled_http_request(tmp_path, tiny):
    server = StallServer()
    try:
        p = start(tmp_path, tiny, "vlm=vllm", f"vlm.base_url={server.url}", "vlm.model=stall")
        wait_for(server.posts.is_set)
        code, took, err = stop(p, signal.SIGINT)
    finally:
        server.close()
    assert code == 130, err
    assert took < 90, took  # not (max_retries + 1) x timeout_s = 720 s; generous for a loaded box
    assert "Traceback" not in err and "SIGINT: stopping" in err
    check_folder(tmp_path / "results" / "stop", 0)


def test_sigterm_keeps_finished_episodes_and_a_rerun_resumes(tmp_path, tiny):
    mark = tmp_path / "stalled"
    over = ("vlm=scripted", "vlm.replies=null", "vlm.fn=tests.runtime.stubs.stall_on_blue")
    p = start(tmp_path, tiny, *over, env={"TEA_TEST_STALL": str(mark)})
    wait_for(mark.exists)  # farm_1 is finished; farm_2's first request stalls
    code, took, err = stop(p, signal.SIGTERM)
    assert code == 143, err
    assert took < 90, took  # not the stub's hour-long stall; generous for a loaded box
    assert "Traceback" not in err
    out = tmp_path / "results" / "stop"
    check_folder(out, 1)
    assert (out / "farm_1" / "evaluate.json").is_file() and not (out / "farm_2").exists()
    before = (out / "farm_1" / "predict.json").read_bytes()
    # the same command again, the model answering now: only farm_2 runs
    p = start(tmp_path, tiny, *over)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert s["count"] == 2 and not s.get("interrupted")
    assert (out / "farm_1" / "predict.json").read_bytes() == before
    assert "1 finished before, 1 to run" in (out / "run.log").read_text()


def test_a_second_ctrl_c_exits_at_once_without_a_traceback(tmp_path, tiny):
    mark = tmp_path / "writing"
    p = start(tmp_path, tiny, "experiment=fixed", "stop_grace_s=600",
              "+callbacks.slow._target_=tests.runtime.stubs.SlowEnd", f"+callbacks.slow.mark={mark}")
    wait_for(mark.exists)  # an episode is being written (a slow callback): the first Ctrl-C waits for it
    p.send_signal(signal.SIGINT)
    time.sleep(1.5)
    assert p.poll() is None  # the grace period (600 s here) for an episode being written
    code, took, err = stop(p, signal.SIGINT)
    assert code == 130 and took < 90, (code, took, err)  # not the 600 s grace
    assert "Traceback" not in err and "SIGINT again: exiting now" in err


def test_a_stop_cancels_every_backend_that_can(tmp_path, tiny):
    from tea.runtime.runner import Runner
    from tests.conftest import compose_run_cfg

    r = Runner(compose_run_cfg(tiny, tmp_path / "c", "experiment=agrivln", "vlm=scripted", "vlm.replies=[x]"))
    calls = []
    for m in r.components.models.values():  # one instance serves every role ("same")
        inner = getattr(m, "inner", m)
        inner.cancel = lambda inner=inner: calls.append(id(inner))
    r.signals.request(signal.SIGTERM)
    assert r.stop.is_set() and r.exit_code == 143 and len(calls) == len(set(calls)) == 1
