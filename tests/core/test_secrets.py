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

from tea.core import secrets
REPO = Path(__file__).resolve().parents[2]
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
              f"+vlm.extra_body.api_key={BODY_CANARY}", "tracker._target_=tests.core.test_secrets.FileTracker",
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

    from tea.callbacks.trackers import WandbTracker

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

    from tea.core import secrets
    def full(text):
        for s in secrets._ordered:
            text = text.replace(s, secrets.REDACTED)
        for pat, repl, *_ in secrets._PATTERNS:
            text = pat.sub(repl, text)
        return text

    rng = random.Random(3)
    words = ["Bearer", "BASIC", "baſic", "sk-", "api_key", "X-API-KEY", "Passwd", "password", "secret",
             "access-token", "=", ": ", '"', " ", "abcdefghijklmnop1234", "the robot", "\n", "ſecret",
             "http://", "://", "u:", "@", "?", "&", "key", "TOKEN", "sig", ";"]
    for _ in range(3000):
        text = "".join(rng.choice(words) for _ in range(rng.randint(0, 8)))
        assert secrets.scrub(text) == full(text), text
    assert secrets.scrub("a long reply without credentials " * 1000) == "a long reply without credentials " * 1000


# --------------------------------------------------------------------------- credentials in URLs (issue 22)

URL_CANARY = "S3CRETPASS"


def test_url_credentials_from_argv_are_registered_and_scrubbed():
    secrets.register_argv(["vlm.base_url=http://user:argvPASS1234@127.0.0.1:9/v1",
                           "+vlm.extra_url=https://h.example/v1?api_key=argvQUERYkey&x=1&token=argvTOKEN99",
                           "-m", "x=http://a:sweepONE777@h/v1,http://b:sweepTWO777@h/v1"])
    text = ("failed: argvPASS1234 / argvQUERYkey / argvTOKEN99 / sweepONE777 / sweepTWO777 "
            "at http://user:argvPASS1234@127.0.0.1:9/v1")
    clean = secrets.scrub(text)
    for s in ("argvPASS1234", "argvQUERYkey", "argvTOKEN99", "sweepONE777", "sweepTWO777"):
        assert s not in clean
    assert f"http://user:{secrets.REDACTED}@127.0.0.1:9/v1" in clean  # the host stays readable


def test_url_credentials_from_the_config_are_registered():
    secrets.register_config({"vlm": {"base_url": "http://u:cfgPASS5678@h:8000/v1"},
                             "roles": [{"url": "https://h/v1?key=cfgQUERY5678&model=m"}],
                             "plain": "http://h/v1", "note": "not a url cfgPLAIN5678"})
    clean = secrets.scrub("cfgPASS5678 cfgQUERY5678 cfgPLAIN5678")
    assert "cfgPASS5678" not in clean and "cfgQUERY5678" not in clean
    assert "cfgPLAIN5678" in clean  # only credentials, not every string of the config


def test_url_patterns_scrub_unregistered_and_short_credentials():
    """A URL seen only in a message (a library's error, a server's echo) still loses its password and keys."""
    s = secrets.scrub("GET http://bob:pw@10.0.0.1/v1/models?key=k1&model=m&sig=abc; then ftp://x:y@h/")
    assert s == (f"GET http://bob:{secrets.REDACTED}@10.0.0.1/v1/models?key={secrets.REDACTED}&model=m"
                 f"&sig={secrets.REDACTED}; then ftp://x:{secrets.REDACTED}@h/")
    assert secrets.scrub("http://10.0.0.1:8000/v1?model=m") == "http://10.0.0.1:8000/v1?model=m"
    assert secrets.url_secrets("http://user:p%40ss-word@h/") == ["p%40ss-word", "p@ss-word"]
    assert secrets.url_secrets("https://ghp_0123456789abcdefXYZ@h/") == ["ghp_0123456789abcdefXYZ"] * 2
    assert secrets.url_secrets("ssh://git@h/r") == [] and secrets.url_secrets("not a url") == []


def test_dirname_leaves_url_credentials_out_and_never_nests():
    name = secrets.override_dirname(
        ["vlm.base_url=http://user:dirPASS123@127.0.0.1:9/v1?api_key=dirKEY123&m=1", "alarm.tau=0.30000000000000004",
         "alarm.tau_plus=1.10", "alarm.tau_minus=0.5439321535345922", "x=a/b%c", "y=a_b"], [])
    assert name == "alarm.tau=0.3,alarm.tau_minus=0.543932,alarm.tau_plus=1.10,vlm.base_url=http:%2F%2F127.0.0.1:9%2Fv1?m=1,x=a%2Fb%25c,y=a_b"
    assert "/" not in name and "dirPASS" not in name and "dirKEY" not in name
    # one-to-one: values that differ give folders that differ
    assert secrets.override_dirname(["x=a/b"], []) != secrets.override_dirname(["x=a%2Fb"], [])
    many = [f"k{i}=value-{i:03d}" for i in range(41)]
    long = secrets.override_dirname(many[:40], [])
    assert len(long.encode()) <= 255 and long != secrets.override_dirname(many, [])


def test_multirun_folder_name_through_the_resolver():
    """What Hydra evaluates for ``hydra.sweep.subdir`` (conf/config.yaml): the registered ``tea_dirname``."""
    from omegaconf import OmegaConf

    secrets.register_resolvers()
    cfg = OmegaConf.create({
        "task": ["vlm=vllm", "vlm.base_url=http://user:resolvPASS1@127.0.0.1:9/v1", "seed=2", "workers=4",
                 "alarm.tau=0.30000000000000004", "+vlm.extra_body.api_key=resolvKEY12"],
        "exclude": ["workers"],
        "subdir": "${tea_dirname:${task},${exclude}}",
    })
    assert cfg.subdir == "alarm.tau=0.3,seed=2,vlm.base_url=http:%2F%2F127.0.0.1:9%2Fv1,vlm=vllm"


def _assert_nowhere(canary, tmp_path, proc):
    assert canary not in proc.stdout and canary not in proc.stderr, proc.stderr[-2000:]
    for p in tmp_path.rglob("*"):
        assert canary not in p.name, p
        if p.is_file():
            assert canary.encode() not in p.read_bytes(), p


def test_single_run_with_a_url_password_leaks_it_nowhere_at_preflight(tmp_path):
    """Nothing listens on port 9: pre-flight fails; its message names the host, never the password."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "HF_HUB_OFFLINE": "1", "TEA_CACHE": str(tmp_path / "cache")}
    args = ["dataset=a2a", f"dataset.root={tiny_split(tmp_path / 'data')}", "vlm=vllm",
            f"vlm.base_url=http://user:{URL_CANARY}@127.0.0.1:9/v1", "vlm.max_retries=0", "name=url",
            "progress=false"]
    proc = subprocess.run([sys.executable, str(REPO / "run.py"), *args], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=240)
    assert proc.returncode != 0 and "127.0.0.1:9" in proc.stderr, proc.stderr[-2000:]  # the host stays readable
    _assert_nowhere(URL_CANARY, tmp_path, proc)


def test_single_run_with_a_url_password_writes_it_nowhere(tmp_path, echo):
    """A run that gets as far as its episodes (the server refuses every request) with a credential URL in its
    config (``+vlm.extra_body.webhook``; today's transports cannot reach a server through a userinfo URL, so the
    server's own URL stays plain): config.yaml, run.json, run.log, errors.json, summary, the tracker's payloads and
    the console hold the host, never the password."""
    hook = f"http://user:{URL_CANARY}@127.0.0.1:9/hook?token=TOKENcanary42"
    env = {**os.environ, "PYTHONPATH": str(REPO), "TEA_CANARY_KEY": ENV_CANARY, "HF_HUB_OFFLINE": "1",
           "TEA_TEST_TRACKER_FILE": str(tmp_path / "tracker.jsonl"), "TEA_CACHE": str(tmp_path / "cache")}
    args = ["dataset=a2a", f"dataset.root={tiny_split(tmp_path / 'data')}", "vlm=vllm", f"vlm.base_url={echo.base_url}",
            "vlm.model=echo-model", "vlm.api_key_env=TEA_CANARY_KEY", "vlm.max_retries=0", "experiment=agrivln",
            f"+vlm.extra_body.webhook='{hook}'", "tracker._target_=tests.core.test_secrets.FileTracker", "progress=false",
            "name=urlrun"]
    proc = subprocess.run([sys.executable, str(REPO / "run.py"), *args], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=240)
    out = tmp_path / "results" / "urlrun"
    assert (out / "config.yaml").is_file() and (out / "run.json").is_file() and (out / "errors.json").is_file(), \
        (proc.stderr[-2000:], list(tmp_path.rglob("*")))
    assert "127.0.0.1:9/hook" in (out / "config.yaml").read_text()  # the host stays readable
    assert any(r[0] == "POST" for r in echo.requests)
    _assert_nowhere(URL_CANARY, tmp_path, proc)
    _assert_nowhere("TOKENcanary42", tmp_path, proc)
