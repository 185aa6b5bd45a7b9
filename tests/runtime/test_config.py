"""The config schema: a wrong type, choice or range stops the run before anything is built (issue 9, case 2);
every leaf of every shipped option and every _target_ parameter is checked (issue 20, item 5)."""

import copy
import types
import typing
from typing import Annotated, Any, Union
import os
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tea.runtime import config as cs
from tea.runtime.config import problems, validate
from tea.runtime.settings import target_nodes
from tea.core.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "conf"
GROUPS = sorted(p.name for p in CONF.iterdir()
                if p.is_dir() and p.name not in ("hydra", "sweep", "finetune", "__pycache__"))


def compose_cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", *overrides])


@lru_cache(maxsize=None)
def _base(groups: tuple[str, ...]):
    return compose_cfg(*groups)


def quick_cfg(*overrides):
    """compose_cfg for many cases: group choices are composed once, values merged in (composing costs ~1 s here)."""
    groups = tuple(o for o in overrides if (CONF / o.split("=")[0]).is_dir())
    cfg = _base(groups).copy()
    OmegaConf.set_struct(cfg, False)
    values = [o.lstrip("+") for o in overrides if o not in groups]
    return OmegaConf.merge(cfg, OmegaConf.from_dotlist(values)) if values else cfg


@lru_cache(maxsize=None)
def shipped_compositions() -> tuple[tuple[tuple[str, ...], dict], ...]:
    """Every option of every group, several groups per composition (composing is the cost here)."""
    options = {g: sorted(p.stem for p in (CONF / g).glob("*.yaml")) for g in GROUPS}
    out = []
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for i in range(max(len(v) for v in options.values())):
            # agents: through the experiments (agent=oracle with experiment=tea_agrivln's agent.tea is refused)
            choice = tuple(f"{g}={opts[i % len(opts)]}" for g, opts in options.items() if g != "agent")
            cfg = compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", *choice])
            out.append((choice, OmegaConf.to_container(cfg, resolve=True)))
    return tuple(out)


MUST_SHOW = [  # issue 20: leaves the old rule table did not check
    ("sim.footprint.front=abc", "sim.footprint.front", "a number >= 0"),
    ("tea.speculative=maybe", "tea.speculative", "'adaptive', 'always', 'off'"),
    ("writer_threads=-1", "writer_threads", "an integer >= 0"),
    ("vlm.max_concurrency=0", "vlm.max_concurrency", "an integer >= 1"),
    ("vlm.max_reply_bytes=0", "vlm.max_reply_bytes", "an integer >= 1"),
    ("vlm.retry_after_max_s=-1.0", "vlm.retry_after_max_s", "a number >= 0"),
    ("shard=5/2", "shard", "'i/n' with 0 <= i < n"),
    ("objective=XYZ", "objective", "'SR', 'SR_low'"),
    ("sim.collision=bounce", "sim.collision", "one of 'block', 'end'"),
]


@pytest.mark.parametrize("override, key, allowed", [
    ("workers=0", "workers", ">= 1"),
    ("workers=-1", "workers", ">= 1"),
    ("tea.t_z=2", "tea.t_z", "(0, 1]"),  # a zone wider than the image
    ("tea.h_z=0", "tea.h_z", "(0, 1]"),
    ("alarm.tau_plus=abc", "alarm.tau_plus", "[0, 1]"),
    ("alarm.tau_minus=1.5", "alarm.tau_minus", "[0, 1]"),
    ("mode=onlin", "mode", "'online', 'reference'"),
    ("protocol=a2a_v9", "protocol", "'a2a'"),
    ("tea.unlisted=maybe", "tea.unlisted", "'unknown'"),
    ("tea.c_plus=[1,2]", "tea.c_plus", "list of 3"),
    ("tea.c_u=[1,2,256]", "tea.c_u", "in [0, 255]"),
    ("resume=2", "resume", "true or false"),
    ("resume=1", "resume", "true or false"),  # strict: 1 is no boolean
    ("seed='3'", "seed", "an integer"),  # strict: "3" is no integer
    ("evidence.save=all", "evidence.save", "'alarm'"),
    ("dataset.scenes=[3]", "dataset.scenes", "a list of strings"),  # any place prefix: another group's too
    ("sim.footprint.width=0", "sim.footprint.width", "> 0"),
    ("sim.run_suffix.closed_loopp=-x", "sim.run_suffix", "'closed_loop'"),
    ("metrics.gt_robot=cat", "metrics.gt_robot", "'dog'"),
    ("generation.top_p=0", "generation.top_p", "(0, 1] or null"),
    ("decider.fallback_action=[JUMP]", "decider.fallback_action", "'[STOP]'"),
    ("tea.pool_workers=-2", "tea.pool_workers", ">= 0"),
    ("tea.speculative_threads=0", "tea.speculative_threads", "an integer >= 1"),
    ("preflight.timeout_s=.inf", "preflight.timeout_s", "a number > 0"),
    *[m for m in MUST_SHOW if not m[0].startswith("vlm.")],
])
def test_wrong_values_name_key_value_and_what_is_allowed(override, key, allowed):
    with pytest.raises(ConfigError) as info:
        validate(quick_cfg(override))
    msg = str(info.value)
    assert info.value.key == key and allowed in msg and "\n" not in msg, msg
    assert repr(info.value.value) in msg


@pytest.mark.parametrize("overrides, key", [
    (["vlm=gpt41mini", "vlm.timeout_s=0"], "vlm.timeout_s"),
    (["vlm=gpt41mini", "vlm.image_detail=mid"], "vlm.image_detail"),
    (["vlm=gpt41mini", "+vlm.transport=grpc"], "vlm.transport"),
    (["vlm=vllm", "vlm.max_concurrency=0"], "vlm.max_concurrency"),
    (["vlm=vllm", "vlm.original_bytes=maybe"], "vlm.original_bytes"),
    (["vlm=qwen", "vlm.dtype=int3"], "vlm.dtype"),
    (["vlm=qwen", "vlm.min_pixels=500000"], "vlm.min_pixels"),  # above max_pixels
    (["vlm=qwen", "vlm.batching=sometimes"], "vlm.batching"),  # a registry key
    (["vlm=qwen", "+vlm.max_pixel=3"], "vlm.max_pixel"),  # a typo of a known key
    (["llm=gpt41", "llm.max_retries=-1"], "llm.max_retries"),
    (["classifier=vllm", "classifier.batch_concurrency=0"], "classifier.batch_concurrency"),
    (["segmenter=sam2", "segmenter.pred_iou_thresh=1.2"], "segmenter.pred_iou_thresh"),
    (["segmenter=superpixel", "segmenter.algorithm=watershed"], "segmenter.algorithm"),
    (["experiment=fixed", "agent.action=[JUMP]"], "agent.action"),
    (["tracker=wandb", "tracker.mode=loud"], "tracker.mode"),
    (["dataset.root.workers=-1"], "dataset.root.workers"),  # 0 = every core
    (["dataset.preset=a2b"], "dataset.preset"),
    (["+dataset.root.robots=[cat]"], "dataset.root.robots"),
])
def test_known_keys_of_target_leaves_are_checked(overrides, key):
    errs = problems(quick_cfg(*overrides))
    assert [e.key for e in errs] == [key], [str(e) for e in errs]


@pytest.mark.parametrize("override", [m[0] for m in MUST_SHOW])
def test_the_leaves_that_were_unchecked_stop_the_run(override):
    key, allowed = next((k, a) for o, k, a in MUST_SHOW if o == override)
    with pytest.raises(ConfigError) as info:
        validate(quick_cfg("vlm=vllm", override))
    assert info.value.key == key and allowed in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("overrides, message", [
    (["+alarm.tau_plu=0.3"], "config error: unknown key alarm.tau_plu (did you mean alarm.tau_plus?)"),
    (["+tau_plus=0.3"], "config error: unknown key tau_plus (did you mean alarm.tau_plus?)"),
    (["vlm=qwen", "+vlm.max_pixel=3"], "config error: unknown key vlm.max_pixel (did you mean vlm.max_pixels?)"),
    (["+zzqqxx=1"], "config error: unknown key zzqqxx (no such setting)"),
    (["+agent.speculative_threads=8"],  # an execution setting now (tea.runtime.tea_executor.ExecutionConfig)
     "config error: unknown key agent.speculative_threads (did you mean tea.speculative_threads?)"),
])
def test_an_unknown_key_names_the_closest_known_key(overrides, message):
    with pytest.raises(ConfigError) as info:
        validate(quick_cfg(*overrides))
    assert str(info.value) == message


def test_hydra_refusing_an_unknown_key_is_translated():
    from hydra.errors import ConfigCompositionException

    argv = ["vlm=qwen", "vlm.max_pixel=3", "alarm.tau_plu=0.2"]
    with pytest.raises(ConfigCompositionException) as info:
        compose_cfg(*argv)
    msg = cs.explain_compose_error(info.value, argv, str(CONF))
    assert msg == "config error: unknown key vlm.max_pixel (did you mean vlm.max_pixels?)", msg
    with pytest.raises(ConfigCompositionException) as info:
        compose_cfg("vlm=qwne")
    msg = cs.explain_compose_error(info.value, ["vlm=qwne"], str(CONF))
    assert msg.startswith("config error: vlm='qwne' is not allowed: one of 'gpt41'") and "'qwen'" in msg
    assert "\n" not in msg


def test_every_shipped_option_passes():
    for choice, plain in shipped_compositions():
        assert problems(plain) == [], choice
    seen = {c for choice, _ in shipped_compositions() for c in choice}
    assert seen == {f"{g}={p.stem}" for g in GROUPS if g != "agent" for p in (CONF / g).glob("*.yaml")}
    agents = {OmegaConf.load(p)._target_ for p in (CONF / "agent").glob("*.yaml")}
    assert agents == {plain["agent"]["_target_"] for _, plain in shipped_compositions()}


def _leaves(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict) and v:
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}"


def _poisoned(plain, key, value):
    p = copy.deepcopy(plain)
    node = p
    *parents, last = key.split(".")
    for part in parents:
        node = node[part]
    node[last] = value
    return p


def is_checked(tp: Any) -> bool:
    """False when some value of the leaf would pass unchecked (``Any`` somewhere a config value sits)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any or tp is object:
        return False
    if origin is Annotated:
        return is_checked(args[0])
    if origin in (Union, types.UnionType, list, tuple):
        return all(is_checked(a) for a in args if a is not Ellipsis)
    return True  # dict[str, Any] (extra_body): a mapping of the server's own settings, checked as a mapping


POISON = [[{"not": "a config value"}]]  # of no type any leaf may hold


def test_every_leaf_of_every_shipped_option_is_checked():
    """Each leaf of each composition, set to a value it can never hold, must be reported under its own key: a
    leaf the schema does not know or types as Any fails here."""
    unchecked, count = [], 0
    for choice, plain in shipped_compositions():
        for key in _leaves(plain):
            count += 1
            keys = {e.key for e in problems(_poisoned(plain, key, POISON))}
            if key not in keys:
                unchecked.append((key, choice))
    assert not unchecked, unchecked
    assert count > 300  # ~60 leaves of config.yaml and the groups' own, per composition


def test_every_target_parameter_is_checked():
    """Every parameter of every shipped _target_ (not only those the YAML sets) has a type that checks."""
    targets = {n["_target_"] for _, plain in shipped_compositions() for _, n in target_nodes(plain)}
    assert {"tea.vlm.openai_backend.OpenAIChatModel", "tea.vlm.hf.HFChatModel", "tea.segment.sam2.Sam2Segmenter",
            "tea.data.synth.ensure_synthetic", "tea.callbacks.trackers.WandbTracker"} <= targets
    for target in sorted(targets):
        model = cs.node_model("alarm" if target.startswith("tea.method.alarm.") else "x", target)
        assert model is not None, f"{target}: no schema (does not import, or takes **kwargs)"
        for name, tp in model.__tea_types__.items():
            assert is_checked(tp), (target, name, tp)
            errs = cs._errors(model, {name: POISON}, "x.", [])
            assert [e.key for e in errs] == [f"x.{name}"], (target, name)


def test_a_new_parameter_is_known_with_the_range_its_annotation_declares(monkeypatch):
    import tea.segment.zone as zone
    from tea.core.params import NONNEG

    class Wider(zone.ZoneSegmenter):
        def __init__(self, t_z: float = 0.32, b_z: float = 0.4, h_z: float = 0.1,
                     margin: Annotated[int, NONNEG] = 0):
            super().__init__(t_z, b_z, h_z)

    monkeypatch.setattr(zone, "Wider", Wider, raising=False)
    model = cs.node_model("segmenter", "tea.segment.zone.Wider")  # no line of the schema names it
    assert "margin" in model.__tea_types__ and cs._errors(model, {"margin": "wide"}, "segmenter.", [])
    assert [str(e) for e in cs._errors(model, {"margin": -1}, "segmenter.", [])] == [
        "config error: segmenter.margin=-1 is not allowed: an integer >= 0"]


def test_an_unresolvable_value_names_its_key(monkeypatch):
    monkeypatch.delenv("NO_SUCH_VAR_TEA", raising=False)
    with pytest.raises(ConfigError) as info:
        validate(quick_cfg("vlm=vllm", "vlm.model=${oc.env:NO_SUCH_VAR_TEA}"))
    assert info.value.key == "vlm.model" and "does not resolve" in str(info.value)


def test_a_secret_value_is_never_shown():
    with pytest.raises(ConfigError) as info:
        validate(compose_cfg("vlm=gpt41mini", "+vlm.api_key=sk-should-not-print-123456"))
    assert "should-not-print" not in str(info.value) and "vlm.api_key" in str(info.value)


def test_runner_refuses_before_building_anything(tmp_path, monkeypatch):
    import tea.runtime.build
    from tea.runtime.runner import Runner

    def never(*a, **k):
        raise AssertionError("built a component despite a config error")

    monkeypatch.setattr(tea.runtime.build, "build_agent", never)
    cfg = compose_cfg("workers=0")
    with pytest.raises(ConfigError, match="workers=0"):
        Runner(cfg)


def test_resuming_with_only_the_transport_changed_is_accepted(tmp_path):
    from tea.runtime.run_folder import RunFolder, config_hash, plain_config

    a = compose_cfg("vlm=vllm", f"out_dir={tmp_path}")
    b = compose_cfg("vlm=vllm", f"out_dir={tmp_path}", "+vlm.transport=sdk")  # an older config (deprecated key)
    assert config_hash(plain_config(a)) == config_hash(plain_config(b))
    other = compose_cfg("vlm=vllm", "vlm.original_bytes=false")  # what the model receives: not neutral
    assert config_hash(plain_config(a)) != config_hash(plain_config(other))
    for cfg in (a, b):  # b: FatalError "holds a run of a different config" before (transport was not neutral)
        folder = RunFolder(tmp_path / "run")
        try:
            folder.prepare(cfg, {})
        finally:
            folder.close()
            folder.release()


@pytest.mark.parametrize("argv, line", [
    (["sim.collision=bounce"], "tea: config error: sim.collision='bounce' is not allowed: one of 'block', 'end'"),
    (["alarm.tau_plu=0.3"], "tea: config error: unknown key alarm.tau_plu (did you mean alarm.tau_plus?)"),
])
def test_run_py_stops_with_one_line_and_exit_2_before_any_episode(tmp_path, argv, line):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TEA_CACHE": str(tmp_path / "cache")}
    env.pop("HYDRA_FULL_ERROR", None)
    p = subprocess.run([sys.executable, str(ROOT / "run.py"), *argv], capture_output=True, text=True, cwd=tmp_path,
                       env=env, timeout=300)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == [line], p.stderr
    assert not list(tmp_path.glob("results/*")) and not (tmp_path / "cache").exists()  # no run folder, no split
