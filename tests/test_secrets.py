"""Secrets (issue 9, case 3): one redaction path for every string that leaves the process.

The end-to-end tests run ``run.py`` against a local server that echoes the Authorization header and the request's
``api_key`` in its 4xx bodies, with a key in the environment and another in an override, in a single run and a
multirun; afterwards neither canary is in any file, log, console output, folder name or tracker payload.
"""

import json
import os
import subprocess
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from tea import secrets

REPO = Path(__file__).resolve().parent.parent
# no "sk-" / "Bearer" shape on purpose: only the registry of known values can catch these
ENV_CANARY = "CANARYenv7f3a9c1e5b2d"
BODY_CANARY = "CANARYbody0c9e4d2a7f61"


class EchoServer:
    """``GET /v1/models`` lists ``model``; ``POST`` answers ``status`` with the credentials echoed back as text."""

    def __init__(self, model="echo-model", status=400, models_status=200):
        self.model, self.status, self.models_status = model, status, models_status
        self.requests = []
        srv = self

        class H(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.0"

            def log_message(self, *a):
                pass

            def _send(self, status, data: bytes, ctype="application/json"):
                self.send_response(status)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def do_GET(self):
                srv.requests.append(("GET", self.path, dict(self.headers)))
                if self.path.rstrip("/").endswith("/models"):
                    body = {"object": "list", "data": [{"id": srv.model, "object": "model"}]}
                    self._send(srv.models_status, json.dumps(body).encode())
                else:
                    self._send(404, b"{}")

            def do_POST(self):
                n = int(self.headers.get("content-length", 0))
                body = json.loads(self.rfile.read(n) or b"{}")
                srv.requests.append(("POST", self.path, dict(self.headers)))
                auth = self.headers.get("Authorization", "").split()[-1]
                text = f"denied: you sent {auth} and {body.get('api_key', '')}"
                self._send(srv.status, json.dumps({"error": {"message": text, "type": "echo"}}).encode())

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.httpd.daemon_threads = True
        self.base_url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def echo():
    s = EchoServer()
    yield s
    s.close()


class FileTracker:
    """A fake tracker that appends every payload it gets to $TEA_TEST_TRACKER_FILE (selected by _target_)."""

    def __init__(self):
        self.path = Path(os.environ["TEA_TEST_TRACKER_FILE"])

    def _put(self, kind, payload):
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(json.dumps({kind: payload}, default=str) + "\n")

    def start(self, run_name, config):
        self._put("start", {"name": run_name, "config": config})

    def log_episode(self, row):
        self._put("episode", row)

    def log_summary(self, summary):
        self._put("summary", summary)

    def finish(self):
        self._put("finish", True)


# --------------------------------------------------------------------------- units


def test_redaction_of_registered_values_patterns_and_argv():
    secrets.register("plain-registered-value-42")
    s = secrets.scrub("a plain-registered-value-42 b; Authorization: Bearer abcdefghij123; key sk-abcdefghijklmnop")
    assert "plain-registered" not in s and "abcdefghij123" not in s and "sk-abcdefghijklmnop" not in s
    assert secrets.redact_argv(["+vlm.extra_body.api_key=zzz-secret-zzz", "vlm.api_key_env=MY_KEY", "workers=2"]) == [
        "+vlm.extra_body.api_key=" + secrets.REDACTED, "vlm.api_key_env=MY_KEY", "workers=2"]
    assert secrets.override_dirname(["+vlm.extra_body.api_key=zzz", "seed=1", "workers=2"], ["workers"]) == "seed=1"
    red = secrets.redact({"vlm": {"api_key": "x" * 10, "api_key_env": "OPENAI_API_KEY", "note": "plain-registered-value-42"}})
    assert red == {"vlm": {"api_key": secrets.REDACTED, "api_key_env": "OPENAI_API_KEY", "note": secrets.REDACTED}}


def test_log_records_are_scrubbed_whatever_the_handler(caplog):
    import logging

    secrets.install_logging()
    secrets.register("logged-secret-value-77")
    logging.getLogger("some.library").warning("header was %s", "logged-secret-value-77")
    assert "logged-secret-value-77" not in caplog.text and secrets.REDACTED in caplog.text


def test_rejected_request_echoing_the_key_is_redacted(echo, monkeypatch):
    """Non-retried 4xx errors used to skip the redaction."""
    from tea.vlm.base import Message
    from tea.vlm.openai_backend import OpenAIChatModel, RequestRejected

    monkeypatch.setenv("TEA_TEST_ECHO_KEY", "unit-canary-key-9876543")
    m = OpenAIChatModel("echo-model", base_url=echo.base_url, api_key_env="TEA_TEST_ECHO_KEY", max_retries=0)
    with pytest.raises(RequestRejected) as info:
        m.chat([Message.text("user", "hi")])
    assert "unit-canary-key" not in str(info.value) and echo.base_url in str(info.value)
    assert info.value.__cause__ is None and info.value.__context__ is None


# --------------------------------------------------------------------------- end to end


def tiny_split(root: Path) -> Path:
    from tests.conftest import make_episode

    make_episode(root, "farm_1")
    return root


def _run(args, tmp_path, echo, timeout=240):
    env = {**os.environ, "PYTHONPATH": str(REPO), "TEA_CANARY_KEY": ENV_CANARY, "HF_HUB_OFFLINE": "1",
           "TEA_TEST_TRACKER_FILE": str(tmp_path / "tracker.jsonl"), "TEA_CACHE": str(tmp_path / "cache")}
    common = ["dataset=a2a", f"dataset.root={tiny_split(tmp_path / 'data')}", "vlm=vllm", f"vlm.base_url={echo.base_url}",
              "vlm.model=echo-model", "vlm.api_key_env=TEA_CANARY_KEY", "vlm.max_retries=0", "experiment=agrivln",
              f"+vlm.extra_body.api_key={BODY_CANARY}", "tracker._target_=tests.test_secrets.FileTracker",
              "progress=false"]
    flags = [a for a in args if a.startswith("-")]
    rest = [a for a in args if not a.startswith("-")]
    return subprocess.run([sys.executable, str(REPO / "run.py"), *flags, *common, *rest], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _assert_no_canary(tmp_path, proc):
    for c in (ENV_CANARY, BODY_CANARY):
        assert c not in proc.stdout and c not in proc.stderr, (c, proc.stdout[-2000:], proc.stderr[-2000:])
        for p in tmp_path.rglob("*"):
            assert c not in p.name, p
            if p.is_file():
                assert c.encode() not in p.read_bytes(), p


def test_single_run_leaks_no_key(tmp_path, echo):
    proc = _run(["name=single"], tmp_path, echo)
    out = tmp_path / "results" / "single"
    assert echo.requests and any(r[0] == "POST" for r in echo.requests)  # the server did get (and echo) the keys
    errors = json.loads((out / "errors.json").read_text())
    assert errors and errors[0]["kind"] == "run" and "denied" in errors[0]["reason"]
    assert proc.returncode != 0 and "no episode was scored" in proc.stderr  # no objective, never 0.0
    assert (out / "run.log").read_text() and (tmp_path / "tracker.jsonl").read_text()
    assert secrets.REDACTED in json.dumps(json.loads((out / "run.json").read_text())["argv"])
    _assert_no_canary(tmp_path, proc)


def test_multirun_leaks_no_key_into_folders_or_hydra_files(tmp_path, echo):
    proc = _run(["-m", "seed=1,2", "sweep_name=sw"], tmp_path, echo)
    sweep = tmp_path / "results" / "sweeps" / "sw"
    jobs = sorted(str(p.parent.relative_to(sweep)) for p in sweep.rglob("run.json"))
    assert len(jobs) == 2 and "seed=1" in jobs[0] and "seed=2" in jobs[1]
    assert not any("extra_body" in j for j in jobs)  # secret-looking keys are left out of the override dirname
    assert "extra_body.api_key=" + secrets.REDACTED in (sweep / "multirun.yaml").read_text()
    assert proc.returncode != 0  # both jobs scored nothing: failed, not 0.0
    _assert_no_canary(tmp_path, proc)


def test_wandb_sees_a_redacted_command_line(monkeypatch):
    import types

    from tea.track import WandbTracker

    seen = {}
    fake = types.SimpleNamespace(init=lambda **kw: seen.update(argv=list(sys.argv), config=kw["config"]) or object(),
                                 Settings=lambda **kw: kw)
    monkeypatch.setitem(sys.modules, "wandb", fake)
    monkeypatch.setattr(sys, "argv", ["run.py", "+vlm.extra_body.api_key=wandb-canary-123456", "seed=1"])
    WandbTracker(mode="disabled").start("r", {"a": 1})
    assert seen["argv"] == ["run.py", "+vlm.extra_body.api_key=" + secrets.REDACTED, "seed=1"]
    assert sys.argv[1] == "+vlm.extra_body.api_key=wandb-canary-123456"  # restored afterwards


def test_scrub_skips_only_the_patterns_a_text_cannot_match():
    """The keyword pre-check never changes the result: same output as running every pattern."""
    import random

    from tea import secrets

    def full(text):
        for s in secrets._ordered:
            text = text.replace(s, secrets.REDACTED)
        for pat, repl in secrets._PATTERNS:
            text = pat.sub(repl, text)
        return text

    rng = random.Random(3)
    words = ["Bearer", "BASIC", "baſic", "sk-", "api_key", "X-API-KEY", "Passwd", "password", "secret",
             "access-token", "=", ": ", '"', " ", "abcdefghijklmnop1234", "the robot", "\n", "ſecret"]
    for _ in range(3000):
        text = "".join(rng.choice(words) for _ in range(rng.randint(0, 8)))
        assert secrets.scrub(text) == full(text), text
    assert secrets.scrub("a long reply without credentials " * 1000) == "a long reply without credentials " * 1000
