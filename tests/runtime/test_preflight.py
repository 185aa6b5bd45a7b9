"""Pre-flight (issue 9, cases 1 and 6): a component that cannot work stops the run before the first episode with
one line and writes nothing; only genuinely per-episode problems stay per episode."""

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tea.core.errors import PreflightError
from tea.runtime.runner import Runner
from tests.runtime.test_config import compose_cfg
from tests.core.test_secrets import EchoServer

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def data(tmp_path):
    from tests.conftest import make_episode

    make_episode(tmp_path / "data", "farm_1")
    return tmp_path / "data"


def refused(tmp_path, *overrides, match):
    """Runner.run() raises PreflightError matching ``match``; no episode ran and no run folder was written."""
    out = tmp_path / "out"
    runner = Runner(compose_cfg(f"out_dir={out}", "progress=false", f"cache.dir={tmp_path / 'cache'}", *overrides))
    runner.run_one = lambda ep: pytest.fail("an episode ran despite a start-up failure")
    with pytest.raises(PreflightError, match=match) as info:
        runner.run()
    assert "\n" not in str(info.value)
    assert not out.exists()
    return str(info.value)


def test_missing_local_weights_never_try_the_hub(tmp_path, data, monkeypatch):
    from huggingface_hub import constants

    monkeypatch.setenv("HF_HUB_OFFLINE", "0")  # even online, no hub retries unless downloads are allowed
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)  # read once at its import
    msg = refused(tmp_path, "dataset=a2a", f"dataset.root={data}", "vlm=qwen",
                  f"vlm.checkpoints_dir={tmp_path / 'ckpt'}", match="allow_download")
    assert str(tmp_path / "ckpt" / "Qwen2.5-VL-7B-Instruct") in msg


def test_missing_sam2_weights(tmp_path, data):
    msg = refused(tmp_path, "dataset=a2a", f"dataset.root={data}", "segmenter=sam2",
                  f"segmenter.checkpoints_dir={tmp_path / 'ckpt'}", match="SAM2 weights")
    assert str(tmp_path / "ckpt" / "sam2.1-hiera-large") in msg


def test_missing_api_key_names_the_variable(tmp_path, data, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    refused(tmp_path, "dataset=a2a", f"dataset.root={data}", "vlm=gpt41mini", match="OPENAI_API_KEY")


def test_dead_server_is_named_with_its_url(tmp_path, data):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/v1"
    t0 = time.perf_counter()
    msg = refused(tmp_path, "dataset=a2a", f"dataset.root={data}", "vlm=vllm", f"vlm.base_url={url}", match=url)
    assert "refused the connection" in msg and "did not answer" not in msg  # refused, not timed out
    assert time.perf_counter() - t0 < 60  # not ~35 s per episode of retries


def test_a_server_that_never_answers_times_out_with_one_line(tmp_path, data):
    with socket.socket() as s:  # listens (the connection is made) but never replies
        s.bind(("127.0.0.1", 0))
        s.listen(4)
        url = f"http://127.0.0.1:{s.getsockname()[1]}/v1"
        msg = refused(tmp_path, "dataset=a2a", f"dataset.root={data}", "vlm=vllm", f"vlm.base_url={url}",
                      "preflight.timeout_s=0.5", match="did not answer within 0.5 s")
    assert url in msg


@pytest.mark.parametrize("status, models_status, model, match", [
    (200, 200, "other-model", "does not serve 'wanted-model'.*other-model"),
    (200, 401, "wanted-model", "refused the API key"),
])
def test_server_that_cannot_serve_us(tmp_path, data, status, models_status, model, match):
    srv = EchoServer(model=model, status=status, models_status=models_status)
    try:
        refused(tmp_path, "dataset=a2a", f"dataset.root={data}", "vlm=vllm", f"vlm.base_url={srv.base_url}",
                "vlm.model=wanted-model", match=match)
    finally:
        srv.close()


def test_every_missing_weight_is_listed_at_once(tmp_path, data):
    msg = refused(tmp_path, "dataset=a2a", f"dataset.root={data}", "segmenter=sam2", "vlm=qwen",
                  f"segmenter.checkpoints_dir={tmp_path / 'ckpt'}", f"vlm.checkpoints_dir={tmp_path / 'ckpt'}",
                  match="2 problems stop this run")
    assert "(1)" in msg and "Qwen2.5-VL-7B-Instruct" in msg and "(2) segmenter sam2: SAM2 weights" in msg


def test_missing_extras_are_named_for_every_component_not_wrapped_by_hydra(tmp_path, data, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "transformers" else real(name, *a))
    for mod in [m for m in sys.modules if m == "transformers" or m.startswith("transformers.")]:
        monkeypatch.delitem(sys.modules, mod)
    from tea.core.errors import MissingExtra  # noqa: F401  (what the constructors raise)

    with pytest.raises(PreflightError) as info:
        Runner(compose_cfg(f"out_dir={tmp_path / 'o'}", "dataset=a2a", f"dataset.root={data}", "segmenter=sam2",
                           "vlm=qwen"))
    msg = str(info.value)
    assert msg.startswith("2 problems") and msg.count('pip install -e ".[hf]"') == 2, msg
    assert "InstantiationException" not in msg and "\n" not in msg


@pytest.mark.parametrize("option, extra", [("hydra/sweeper=optuna", "sweep"), ("hydra/launcher=joblib", "sweep"),
                                           ("hydra/launcher=tea_slurm", "slurm")])
def test_a_missing_sweeper_or_launcher_plugin_names_its_extra(option, extra):
    from tea.runtime.config import explain_compose_error

    kind, name = option.removeprefix("hydra/").split("=")
    inner = {"tea_slurm": "submitit_slurm"}.get(name, name)
    text = (f"In 'hydra/{kind}/{name}': Could not load 'hydra/{kind}/{inner}'." if inner != name else
            f"Could not find 'hydra/{kind}/{name}'\nAvailable options in 'hydra/{kind}':\n\tbasic")
    msg = explain_compose_error(Exception(text), ["-m", option], str(REPO / "conf"))
    assert msg.startswith(f"{option} needs its Hydra plugin") and f'pip install -e ".[{extra}]"' in msg


def test_missing_and_empty_dataset_roots(tmp_path):
    refused(tmp_path, "experiment=fixed", "dataset=a2a", f"dataset.root={tmp_path / 'nowhere'}",
            match="dataset root does not exist")
    (tmp_path / "empty").mkdir()
    refused(tmp_path, "experiment=fixed", "dataset=a2a", f"dataset.root={tmp_path / 'empty'}",
            match="no episode folders")


def test_wandb_without_a_login(tmp_path, data, monkeypatch):
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("NETRC", str(tmp_path / "no-netrc"))
    refused(tmp_path, "experiment=fixed", "dataset=a2a", f"dataset.root={data}", "tracker=wandb",
            "tracker.mode=online", "tracker.group=g", match="WANDB_API_KEY")


def test_command_line_exits_nonzero_with_one_line_and_no_folder(tmp_path):
    """`python run.py segmenter=sam2 vlm=qwen` without weights: one line naming where the weights go."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "TEA_CHECKPOINTS": str(tmp_path / "ckpt"), "HF_HUB_OFFLINE": "0",
           "TEA_CACHE": str(tmp_path / "cache")}
    p = subprocess.run([sys.executable, str(REPO / "run.py"), "segmenter=sam2", "vlm=qwen"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("tea: ") and str(tmp_path / "ckpt") in lines[0], p.stderr
    assert "Traceback" not in p.stdout + p.stderr
    # Hydra makes results/<name>/ before the task runs; a run stopped at start-up takes it away again
    assert not (tmp_path / "results").exists() or not any((tmp_path / "results").iterdir())


def test_preflight_takes_the_components_and_times_the_dataset_apart(tmp_path, data, caplog, monkeypatch):
    """``run_preflight`` gets what it checks (models, segmenter, callbacks' checks), not the runner; its time leaves
    out the dataset's load (a synthetic split is generated then), reported apart."""
    import logging
    import re

    from tea.runtime import preflight
    cfg = compose_cfg(f"out_dir={tmp_path / 'o'}", "dataset=a2a", f"dataset.root={data}", "experiment=fixed")
    orig = preflight.load_dataset_checked

    def slow(c):
        time.sleep(1.0)
        return orig(c)

    monkeypatch.setattr(preflight, "load_dataset_checked", slow)
    checked = []
    with caplog.at_level(logging.INFO, logger="tea.runtime.preflight"):
        ds = preflight.run_preflight(cfg, {}, None, [("probe", lambda: checked.append(1))])
    assert checked == [1] and [e.episode_id for e in ds.episodes] == ["farm_1"]
    line = next(r.getMessage() for r in caplog.records if "pre-flight passed" in r.getMessage())
    m = re.search(r"passed in ([\d.]+) s .*dataset ready in ([\d.]+) s", line)
    assert float(m.group(1)) < 0.9 and float(m.group(2)) >= 1.0, line

    def refuse():
        raise PreflightError("probe: not ready")

    with pytest.raises(PreflightError, match="probe: not ready"):
        preflight.run_preflight(cfg, {}, None, [("probe", refuse)])
