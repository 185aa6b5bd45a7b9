"""Shared fixtures: small A2A-format episodes written with the project's own writer."""

from __future__ import annotations

import copy
import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
# one OpenMP thread (torch, OpenBLAS), here and in the subprocesses: on a busy 2-core box a second thread mostly
# spins; the torch tests (fine-tuning, tests/scripts/test_gpu_check.py) took twice the CPU time with two
os.environ.setdefault("OMP_NUM_THREADS", "1")

from tea.data.writer import write_episode  # noqa: E402
from tea.core.types import LabelSpan, ticks_until  # noqa: E402

# SPEC section 3 worked example: WAIT[0,1], FWD[1,8], LEFT[8,10], FWD[10,14], STOP[14,999], length 15 m
def blank_frames(last_tick: int, h: int = 360, w: int = 640, value: int = 96) -> dict:
    """Plain grey frames for ticks 0..last_tick (tests that only need the files to exist)."""
    import numpy as np

    img = np.full((h, w, 3), value, dtype=np.uint8)
    return {k: img for k in range(last_tick + 1)}


WORKED_LABELS = (
    LabelSpan(0.0, 1.0, "[WAIT]"),
    LabelSpan(1.0, 8.0, "[FORWARD]"),
    LabelSpan(8.0, 10.0, "[LEFT ROTATE]"),
    LabelSpan(10.0, 14.0, "[FORWARD]"),
    LabelSpan(14.0, 999.0, "[STOP]"),
)


def make_episode(root, episode_id="farm_1", labels=WORKED_LABELS, length=15.0, instruction="Walk to the red pots.",
                 extra_ticks=3):
    from tea.data.a2a import load_episode

    last = ticks_until(labels[-1].start + 0.4) + extra_ticks
    path = write_episode(root, episode_id, instruction, length, labels, blank_frames(last, h=360, w=640))
    return load_episode(path)


@pytest.fixture
def worked_episode(tmp_path):
    return make_episode(tmp_path)


# --------------------------------------------------------------------------- a tiny synthetic split and one TEA run
# (shared by the sweep, tracker and report tests; session-scoped so each is made once)

CONF_DIR = __import__("pathlib").Path(__file__).resolve().parent.parent / "conf"


@pytest.fixture(scope="session")
def synth_split(tmp_path_factory):
    """Two synthetic A2A episodes (farm_1, village_1) with ground truth."""
    from tea.data.synth import ensure_synthetic

    return ensure_synthetic(tmp_path_factory.mktemp("split"), episodes_per_scene=1, seed=3, scenes=["farm", "village"])


def _compose_run_cfg(paths: dict, overrides):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=[
            "dataset=a2a", *(f"{k}={v}" for k, v in paths.items()), "progress=false", *overrides])


_PATH_KEYS = ("dataset.root", "out_dir", "name", "cache.dir")
_COMPOSED: dict = {}  # overrides -> the config composed with placeholder paths (never handed out: copies are)


def _plain_string(value: str) -> bool:
    """Whether Hydra reads ``key=value`` as this very string (not a number, bool, null, list, quote or sweep)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        return OverridesParser.create().parse_override(f"k={value}").value() == value
    except Exception:
        return False


def compose_run_cfg(split, out, *overrides, name=None):
    """The main job's config on ``split``, results in ``out`` (run name: ``name`` or the folder's name).

    Composing costs ~0.25 s of CPU and most tests compose a config that differs from an earlier one only in these
    four paths, so each list of ``overrides`` is composed once (with placeholder paths) and the paths are set on a
    deep copy: the same config as composing with them, as long as Hydra reads each path as that plain string and no
    override sets one of the four keys itself (otherwise it is composed as is)."""
    from omegaconf import OmegaConf

    paths = {"dataset.root": str(split), "out_dir": str(out), "name": name or out.name,
             "cache.dir": str(out.parent / "cache")}
    keys = {o.lstrip("+~").split("=", 1)[0] for o in overrides}
    if keys & {*_PATH_KEYS, "cache"} or not all(map(_plain_string, paths.values())):
        return _compose_run_cfg(paths, overrides)
    if overrides not in _COMPOSED:
        try:
            placeholders = {k: "placeholder_" + k.replace(".", "_") for k in _PATH_KEYS}
            _COMPOSED[overrides] = _compose_run_cfg(placeholders, overrides)
        except Exception:  # the error is the real composition's, paths and all
            return _compose_run_cfg(paths, overrides)
    cfg = copy.deepcopy(_COMPOSED[overrides])
    for key, value in paths.items():
        OmegaConf.update(cfg, key, value)
    return cfg


_SHIPPED: dict = {}


def compose_shipped(*overrides):
    """The shipped config (``name=t``, ``out_dir=/tmp/unused``) with ``overrides``: composed once per session per
    list of overrides (tests/test_config.py and tests/test_config_all.py compose many of the same), a deep copy."""
    if overrides not in _SHIPPED:
        from hydra import compose, initialize_config_dir

        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            _SHIPPED[overrides] = compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", *overrides])
    return copy.deepcopy(_SHIPPED[overrides])


@pytest.fixture(scope="session")
def tea_run_dir(synth_split, tmp_path_factory):
    """A finished TEA-AgriVLN run folder (heuristic stand-in; the zone segmenter keeps it fast), evidence on
    every TEA step (at most 3 per episode)."""
    from tea.runtime.runner import Runner

    out = tmp_path_factory.mktemp("runs") / "tea_agrivln-a2a-heuristic-zone"
    Runner(compose_run_cfg(synth_split, out, "segmenter=zone", "evidence.save=tea", "evidence.max_per_episode=3")).run()
    return out


@pytest.fixture(scope="session")
def run_py_help() -> str:
    """`python run.py --help` from the repository root, with nothing of the environment but PATH and PYTHONPATH:
    its text, run once for the tests that read it (tests/test_config_all.py, tests/test_wheel.py)."""
    import subprocess
    import sys

    root = CONF_DIR.parent
    p = subprocess.run([sys.executable, str(root / "run.py"), "--help"], capture_output=True, text=True, cwd=root,
                       env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"}, timeout=120)
    assert p.returncode == 0, p.stderr
    return p.stdout
