"""scripts/serve_vllm.sh builds the vllm command line (a stand-in vllm prints its arguments)."""

import os
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "serve_vllm.sh"


def _run(tmp_path, *args, **env):
    fake = tmp_path / "vllm"
    fake.write_text("#!/usr/bin/env bash\nfor a in \"$@\"; do echo \"ARG:$a\"; done\n")
    fake.chmod(0o755)
    e = {k: v for k, v in os.environ.items() if k not in ("VLLM_API_KEY", "TEA_MAX_SEGMENTS")}
    e.update(VLLM=str(fake), **env)
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, env=e, timeout=30)


def _args(r):
    return [line[4:] for line in r.stdout.splitlines() if line.startswith("ARG:")]


def test_prefix_caching_and_image_limit(tmp_path):
    r = _run(tmp_path, "Qwen/Qwen2.5-VL-7B-Instruct", "8123", "--max-num-seqs", "32")
    assert r.returncode == 0, r.stderr
    a = _args(r)
    assert a[:4] == ["serve", "Qwen/Qwen2.5-VL-7B-Instruct", "--port", "8123"]
    assert "--enable-prefix-caching" in a
    assert a[a.index("--limit-mm-per-prompt") + 1] == '{"image": 64}'  # 1 frame + 62 segments + 1 map
    assert a[-2:] == ["--max-num-seqs", "32"]  # extra arguments pass through


def test_segment_cap_key_and_errors(tmp_path):
    r = _run(tmp_path, "m", TEA_MAX_SEGMENTS="30", VLLM_API_KEY="sk-test-not-printed")
    a = _args(r)
    assert a[a.index("--port") + 1] == "8000" and a[a.index("--limit-mm-per-prompt") + 1] == '{"image": 32}'
    assert a[a.index("--api-key") + 1] == "sk-test-not-printed" and "sk-test" not in r.stderr  # key not echoed
    assert _run(tmp_path, "m", TEA_MAX_SEGMENTS="many").returncode == 2
    assert _run(tmp_path).returncode == 2  # no model: usage
    missing = subprocess.run(["bash", str(SCRIPT), "m"], capture_output=True, text=True, timeout=30,
                             env={**os.environ, "VLLM": str(tmp_path / "nope")})
    assert missing.returncode == 127 and "not found" in missing.stderr
