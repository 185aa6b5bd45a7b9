"""Where each section of the run's config is declared, and which of its settings are result-neutral.

Fixed sections come from the code that takes them (``SECTIONS``), ``_target_`` groups from their target's parameters
(``target_entries``), the leaves no component takes (name, workers, shard, cache, ...) from ``RunSettings``; ranges,
choices and ``NEUTRAL`` sit on those annotations (``tea.core.params``). Readers: the schema (``tea.runtime.config``)
and ``neutral_paths(config)``, the dotted keys that change no episode's result, which the resume hash
(``run_folder.config_hash``), the run folder's name (``naming``) and the report's labels (``tea.report.labels``)
leave out; ``neutral_keys()`` is the same without a config (for a group: its shipped options' components').
"""

from __future__ import annotations

import functools
import importlib
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, is_dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import AfterValidator

from tea.core.params import NEUTRAL, NONNEG, ONE_UP, POS, Allowed, dataclass_entries, is_neutral, signature_entries
from tea.core.types import HORIZONS
from tea.data.a2a import load_dataset
from tea.data.synth.generate import SynthParams
from tea.data.synth.gt import ROBOTS
from tea.data.synth.presets import PRESETS
from tea.experiments.sweep import OBJECTIVES, TEA_OBJECTIVES
from tea.method.alarm import rule_parameters
from tea.method.decide import DecisionMaker
from tea.method.plan import Planner
from tea.method.tea_module import TEAConfig
from tea.runtime.loop import MODES, STATES_LOGGED_AT
from tea.runtime.shard import parse_shard
from tea.runtime.tea_executor import ExecutionConfig
from tea.score.protocol import PROTOCOLS
from tea.sim.simulator import SimConfig
from tea.vlm.base import GenerationConfig
from tea.vlm.registry import build_models

_REPEAT_NAME = re.compile(r"(.*)/repeat-\d+")  # repeat=K names its runs <name>/repeat-<k>


def check_name(name: str) -> str:
    """``name`` is the run folder's name under results/: one path component (a repeat's ``<name>/repeat-<k>``: one
    below it), so a run never writes outside results/."""
    text = str(name)
    m = _REPEAT_NAME.fullmatch(text)
    base = m.group(1) if m else text
    if base in ("", ".", "..") or "/" in base or "\\" in base or "\0" in base:
        raise ValueError(f"a run name is one folder name (not empty, no '/', not '.' or '..'), got {text!r}")
    return text


def _check_shard(v: str) -> str:
    parse_shard(v)  # ValueError: reported as a pydantic error on shard
    return v


_OBJECTIVE_NAMES = (*OBJECTIVES, *TEA_OBJECTIVES)
_PROTOCOL_NAMES = tuple(sorted(PROTOCOLS))
_PRESET_NAMES = tuple(PRESETS)


# ----------------------------------------------------------------------------- the leaves no component takes
# Declarations only: conf/config.yaml holds the values; the runtime reads them from the config directly.

@dataclass
class CacheSettings:
    enabled: bool
    dir: str


@dataclass
class MetricsSettings:
    gt_robot: Literal[ROBOTS]


@dataclass
class EvidenceSettings:
    save: Literal["alarm", "tea", "none"]
    max_per_episode: Annotated[int, NONNEG]


@dataclass
class PreflightSettings:
    enabled: bool
    check_server: bool
    timeout_s: Annotated[float, POS]


@dataclass
class LoopSettings:
    horizon: Literal[HORIZONS]
    states_logged_at: Literal[STATES_LOGGED_AT]


@dataclass
class RunSettings:
    """The config's top-level leaves and the sections no component takes. Where a run goes, how fast, what it
    reports and keeps besides its results: neutral."""

    name: Annotated[str, AfterValidator(check_name), Allowed("one folder name (no '/', not '.' or '..')"), NEUTRAL]
    out_dir: Annotated[str, NEUTRAL]
    sweep_name: Annotated[str, NEUTRAL] | None
    seed: int
    objective: Annotated[Literal[_OBJECTIVE_NAMES], NEUTRAL]
    mode: Literal[MODES]
    protocol: Literal[_PROTOCOL_NAMES]
    workers: Annotated[int, ONE_UP, NEUTRAL]
    writer_threads: Annotated[int, NONNEG, NEUTRAL]
    repeat: Annotated[int, ONE_UP]
    shard: Annotated[str, AfterValidator(_check_shard), Allowed("'i/n' with 0 <= i < n"), NEUTRAL] | None
    resume: Annotated[bool | Literal["strict"], NEUTRAL]
    progress: Annotated[bool, NEUTRAL]
    stop_grace_s: Annotated[float, NONNEG, NEUTRAL]
    callbacks: Annotated[dict[str, dict[str, Any] | None] | None, NEUTRAL]  # each a _target_ node
    tracker: Annotated[dict[str, Any] | None, NEUTRAL]  # a _target_ node
    cache: Annotated[CacheSettings, NEUTRAL]
    metrics: Annotated[MetricsSettings, NEUTRAL]
    evidence: Annotated[EvidenceSettings, NEUTRAL]
    preflight: Annotated[PreflightSettings, NEUTRAL]
    loop: LoopSettings


@dataclass
class DatasetSettings:
    """The ``dataset`` section's keys beside ``load_dataset``'s parameters."""

    root: Annotated[str | dict[str, Any], Allowed("a path or a _target_ node")]
    # the synthetic split's preset (conf/dataset/synthetic.yaml); dataset.root.preset, its copy, counts
    preset: Annotated[Literal[_PRESET_NAMES], NEUTRAL] | None


@dataclass
class SimSettings:
    """The ``sim`` section's key beside ``SimConfig``'s fields."""

    run_suffix: dict[Literal[MODES], str]  # naming only: appended to the default run name


# section -> the code declaring its keys (their fields / parameters), each with the parameters the config does not
# set (given by the code that builds it, or declared by another entry)
SECTIONS: dict[str, tuple[tuple[Callable, tuple[str, ...]], ...]] = {
    "tea": ((TEAConfig, ()), (ExecutionConfig, ())),
    "generation": ((GenerationConfig, ()),),
    "planner": ((Planner, ("model", "gen")),),
    "decider": ((DecisionMaker, ("model", "gen")),),
    "sim": ((SimConfig, ()), (SimSettings, ())),
    "dataset": ((load_dataset, ("root", "on_error", "check_frames")), (DatasetSettings, ())),
}
TARGET_GROUPS = ("vlm", "llm", "classifier", "segmenter", "agent", "tracker", "alarm")
MODEL_ROLES = ("vlm", "llm", "classifier")
# filled in by the code, never by the config: the agent's components (tea.runtime.build.build_agent)
INJECTED = ("components",)


def section_entries(section: str) -> list[tuple[str, Any]]:
    """(name, annotation) of a fixed section's keys: the fields of its dataclasses, the keyword parameters of its
    callables (a dataclass-typed one is a subsection)."""
    return [e for obj, skip in SECTIONS[section]
            for e in (dataclass_entries(obj, skip=skip) if is_dataclass(obj) else signature_entries(obj, skip=skip)[0])]


def target_entries(obj: Callable) -> tuple[list[tuple[str, Any]], bool]:
    """(name, annotation) of what a ``_target_`` node may set, and whether the target takes anything (``**kwargs``
    it does not declare)."""
    found, var_kw = signature_entries(obj, skip=INJECTED)
    where = f"{getattr(obj, '__module__', '')}.{getattr(obj, '__name__', '')}"
    if where == "tea.data.synth.generate.ensure_synthetic":  # **kw: the generator's own parameters (None: default)
        found += [(n, t | None) for n, t in dataclass_entries(SynthParams, skip=("episodes_per_scene", "seed"))]
        var_kw = False
    if where.startswith("tea.vlm."):  # taken out by tea.vlm.registry before instantiation
        found += [(n, t | None) for n, t in signature_entries(build_models)[0] if n in ("cache_dir", "cache")]
        found += [("batching", bool | None)]
    return found, var_kw


def node_entries(key: str, target: str) -> list[tuple[str, Any]] | None:
    """The declared keys of the node at ``key`` with this ``_target_``; None when it does not import or takes
    anything."""
    mod, _, name = str(target).rpartition(".")
    try:
        obj = getattr(importlib.import_module(mod), name)
        if key == "alarm":
            return rule_parameters(obj) if callable(obj) else None
    except Exception:
        return None
    found, var_kw = target_entries(obj)
    return None if var_kw else found


def value_at(d: Any, path: Iterable[str]) -> Any:
    """The value at a dotted key's parts in nested mappings (None where one is missing)."""
    for p in path:
        d = d.get(p) if isinstance(d, Mapping) else None
    return d


def target_nodes(plain: Mapping[str, Any]) -> list[tuple[str, dict]]:
    """(dotted key, node) of every ``_target_`` node of a config: the groups, ``dataset.root``, each callback and
    a node a target takes as a parameter (``callbacks.tracker.tracker``) unless it copies one listed already."""
    nodes = [(g, plain.get(g)) for g in TARGET_GROUPS]
    nodes.append(("dataset.root", value_at(plain, ["dataset", "root"])))
    callbacks = plain.get("callbacks")
    if isinstance(callbacks, Mapping):
        nodes += [(f"callbacks.{name}", node) for name, node in callbacks.items()]
    out = [(k, n) for k, n in nodes if isinstance(n, Mapping) and "_target_" in n]
    for key, node in list(out):
        for k, v in node.items():
            if isinstance(v, Mapping) and "_target_" in v and not any(v == n for _, n in out):
                out.append((f"{key}.{k}", v))
    return out


# ----------------------------------------------------------------------------- result-neutral keys

def _neutral_of(prefix: str, found: Iterable[tuple[str, Any]]) -> set[str]:
    out: set[str] = set()
    for name, tp in found:
        if is_neutral(tp):
            out.add(prefix + name)
        elif isinstance(tp, type) and is_dataclass(tp):  # a subsection (sim.footprint, loop)
            out |= _neutral_of(f"{prefix}{name}.", dataclass_entries(tp))
    return out


@functools.cache
def fixed_neutral_paths() -> frozenset[str]:
    """The neutral keys of the top level and the fixed sections (those that are not ``_target_`` nodes)."""
    out = _neutral_of("", dataclass_entries(RunSettings))
    for section in SECTIONS:
        out |= _neutral_of(section + ".", section_entries(section))
    return frozenset(out)


@functools.cache
def _target_neutral(key: str, target: str) -> frozenset[str] | None:
    found = node_entries(key, target)
    return None if found is None else frozenset(_neutral_of("", found))


def neutral_paths(plain: Mapping[str, Any]) -> set[str]:
    """The dotted keys of ``plain`` (a config as a plain dict) that change no episode's result: the fixed sections'
    and, for each ``_target_`` node, its target's neutral parameters (a node whose target is missing or does not
    import: those of the components its group's shipped options name)."""
    out = set(fixed_neutral_paths())
    for group in ("dataset.root", *TARGET_GROUPS):
        node = value_at(plain, group.split("."))
        if isinstance(node, Mapping) and "_target_" not in node:
            out |= {f"{group}.{k}" for k in _shipped_neutral().get(group, ())}
    for key, node in target_nodes(plain):
        if any(key == p or key.startswith(p + ".") for p in out):
            continue  # inside a neutral section (callbacks, tracker)
        group = key if key in TARGET_GROUPS or key == "dataset.root" else None
        own = _target_neutral(key, str(node["_target_"])) if isinstance(node["_target_"], str) else None
        if own is None:
            own = _shipped_neutral().get(group, frozenset())
        out |= {f"{key}.{k}" for k in own}
    return out


def neutral_keys() -> frozenset[str]:
    """``neutral_paths`` without a config: the fixed sections' and, per ``_target_`` group, the neutral
    parameters of the components its shipped options name (the model roles share theirs)."""
    return fixed_neutral_paths() | {f"{group}.{k}" for group, keys in _shipped_neutral().items() for k in keys}


def conf_dir() -> Path | None:
    """The shipped conf/ folder: the source tree's in a checkout, else the copy in the wheel (``tea/conf``)."""
    here = Path(__file__).resolve().parent
    for d in (here.parent.parent / "conf", here.parent / "conf"):
        if (d / "config.yaml").is_file():
            return d
    return None


@functools.cache
def _shipped_neutral() -> dict[str, frozenset[str]]:
    """Per ``_target_`` group (and ``dataset.root``): the neutral parameters of its shipped options' targets."""
    conf = conf_dir()
    targets: dict[str, set[str]] = {}
    if conf is not None:
        for group in (*TARGET_GROUPS, "dataset"):
            for path in sorted((conf / group).glob("*.yaml")):
                try:
                    node = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
                except (OSError, yaml.YAMLError):
                    continue
                if group == "dataset":
                    group_key, node = "dataset.root", node.get("root") if isinstance(node, dict) else None
                else:
                    group_key = group
                if isinstance(node, dict) and isinstance(node.get("_target_"), str):
                    targets.setdefault(group_key, set()).add(node["_target_"])
    pooled = set().union(*(targets.get(r, set()) for r in MODEL_ROLES))  # a role may take any model backend
    for r in MODEL_ROLES:
        targets[r] = set(pooled)
    return {group: frozenset().union(*(_target_neutral(group, t) or () for t in names))
            for group, names in targets.items()}

