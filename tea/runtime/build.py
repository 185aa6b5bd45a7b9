"""Build the run's components from the composed config. Models and the segmenter are built lazily, on first
use, so baselines that need no model (random, fixed, oracle) never load one."""

from __future__ import annotations

from dataclasses import fields
from functools import cached_property
from typing import Any

from hydra.utils import get_object, instantiate
from omegaconf import DictConfig, OmegaConf

from tea.core.frames import DEFAULT_MAX_FRAME_PIXELS
from tea.data.a2a import FRAME_SIZE, load_dataset as _load
from tea.method.alarm import make_rule
from tea.method.decide import DecisionMaker
from tea.method.plan import Planner
from tea.method.tea_module import TEAConfig
from tea.runtime.shard import parse_shard, select_shard
from tea.runtime.tea_executor import ExecutionConfig, TEAExecutor
from tea.vlm.base import GenerationConfig
from tea.vlm.registry import build_models


def role_configs(cfg: DictConfig) -> dict[str, Any]:
    """Model config of each role. ``llm`` and ``classifier`` left empty (``same``) mean: the VLM's config, which
    makes the registry hand all roles one instance (local weights load once)."""
    vlm = cfg.vlm
    out = {"decider": vlm}
    for role, key in (("planner", "llm"), ("classifier", "classifier")):
        node = OmegaConf.select(cfg, key)
        out[role] = node if node is not None and "_target_" in node else vlm
    return out


def generation(cfg: DictConfig) -> GenerationConfig:
    g = cfg.generation
    return GenerationConfig(temperature=float(g.temperature), max_tokens=int(g.max_tokens),
                            top_p=g.get("top_p"), seed=g.get("seed"))


def decider_options(cfg: DictConfig) -> dict[str, Any]:
    """The ``decider`` section as ``DecisionMaker`` keyword arguments."""
    return dict(OmegaConf.to_container(cfg.decider, resolve=True))


def alarm_rule(node: DictConfig):
    """The ``alarm`` group's rule (tea.method.alarm): its ``_target_`` with the node's other keys."""
    params = {k: v for k, v in OmegaConf.to_container(node, resolve=True).items() if not k.startswith("_")}
    return make_rule(get_object(str(node._target_)), params)


def tea_config(cfg: DictConfig) -> TEAConfig:
    """The method's fields of the ``tea`` section."""
    t = OmegaConf.to_container(cfg.tea, resolve=True)
    t = {k: v for k, v in t.items() if k not in _EXECUTION}
    for k in ("c_u", "c_plus", "c_minus", "camera_size"):
        if k in t:
            t[k] = tuple(int(x) for x in t[k])
    return TEAConfig(**t)


def execution_config(cfg: DictConfig) -> ExecutionConfig:
    """The execution fields of the ``tea`` section."""
    t = OmegaConf.to_container(cfg.tea, resolve=True)
    return ExecutionConfig(**{k: v for k, v in t.items() if k in _EXECUTION})


_EXECUTION = {f.name for f in fields(ExecutionConfig)}


class Components:
    """The pieces an agent may need: planner, decision-maker, TEA module. Each is built on first access."""

    def __init__(self, cfg: DictConfig):
        self.cfg = cfg

    @cached_property
    def models(self) -> dict[str, Any]:
        c = self.cfg.cache
        return build_models(role_configs(self.cfg), cache_dir=c.dir if c.enabled else None)

    @cached_property
    def planner(self):
        return Planner(self.models["planner"], generation(self.cfg), max_attempts=self.cfg.planner.max_attempts)

    @cached_property
    def decider(self):
        return DecisionMaker(self.models["decider"], generation(self.cfg), **decider_options(self.cfg))

    @cached_property
    def segmenter(self):
        return instantiate(self.cfg.segmenter)

    @cached_property
    def alarm(self):
        return alarm_rule(self.cfg.alarm)

    @cached_property
    def tea(self):
        c = self.cfg.cache
        return TEAExecutor(self.segmenter, self.models["classifier"], tea_config(self.cfg), generation(self.cfg),
                           cache_dir=c.dir if c.enabled else None, cache=c.enabled, rule=self.alarm,
                           execution=execution_config(self.cfg))


def build_agent(cfg: DictConfig, components: Components | None = None):
    components = components or Components(cfg)
    return instantiate(cfg.agent, components=components, _recursive_=False)


def dataset_root(cfg: DictConfig):
    root = cfg.dataset.root
    if isinstance(root, DictConfig):  # a generator node, e.g. the synthetic split made on first use
        return instantiate(root)
    return root


def shard_spec(cfg: DictConfig) -> tuple[int, int] | None:
    """The run's ``shard`` as (i, n), or None. A malformed value stops the run with one line."""
    try:
        return parse_shard(cfg.get("shard"))
    except ValueError as e:
        raise SystemExit(f"config error: {e}") from None


def _read_as_the_run(d: DictConfig) -> dict[str, Any]:
    """``load_dataset``'s keyword arguments that say how the run reads an episode."""
    return {"ground_file": d.get("ground_file"), "on_error": "skip", "strict": bool(d.get("strict", False)),
            "max_frame_pixels": d.get("max_frame_pixels", DEFAULT_MAX_FRAME_PIXELS)}


def load_dataset(cfg: DictConfig):
    """The selected episodes (``dataset.scenes``, ``ids``, ``limit``), then this run's shard of them (``shard``)."""
    spec = shard_spec(cfg)
    d = cfg.dataset
    size = d.get("frame_size", FRAME_SIZE)
    ds = _load(dataset_root(cfg), scenes=d.get("scenes"), ids=d.get("ids"), limit=d.get("limit"),
               frame_size=None if size is None else tuple(size), **_read_as_the_run(d))
    return select_shard(ds, None if spec is None else f"{spec[0]}/{spec[1]}")


def label_loader(cfg: DictConfig, root: Any):
    """ids -> {id: Episode} of the dataset at ``root`` (the run's, already made): the labels a summary re-derives
    finished folders outside this invocation's selection from (``tea.eval.results.run_summary``); read as the run
    reads them (``dataset.strict``), frames unchecked (a summary scores labels only)."""
    def load(ids):
        ds = _load(root, ids=list(ids), check_frames=False, **_read_as_the_run(cfg.dataset))
        return {ep.episode_id: ep for ep in ds.episodes}

    return load
