"""The config's schema: types, choices and ranges of every key, checked right after composition (before anything
is built), so a mistake stops the run with one line naming the key, the value and what is allowed.

Why a schema table and not Hydra structured configs: our groups are YAML files with ``_target_`` leaves whose
keys differ per backend, experiment overlays patch them, and Hydra's own type errors come as multi-line
tracebacks. A ``Spec`` per key gives one readable line, and the same checks run when a test composes the config
itself (``validate`` is called by ``tea.run.Runner``).

``_target_`` leaves (vlm, llm, classifier, segmenter, agent, tracker) stay free-form: the keys we know are checked
(``LEAF_SPECS``), and a key the target's constructor does not take is an error too (a typo such as
``vlm.max_pixel=`` would otherwise surface only when the model is built).
"""

from __future__ import annotations

import importlib
import inspect
import math
from dataclasses import dataclass
from typing import Any, Mapping

from omegaconf import DictConfig, ListConfig, OmegaConf

from tea.errors import ConfigError

_MISSING = object()


@dataclass(frozen=True)
class Spec:
    """What one key may hold. ``kind``: int | float | str | bool | list | node (a mapping) | any."""

    kind: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[Any, ...] | None = None
    optional: bool = False  # None allowed
    item: "Spec | None" = None  # list items
    length: int | None = None  # exact list length
    or_node: bool = False  # a mapping (a _target_ generator node) is also fine

    def allowed(self) -> str:
        if self.choices is not None:
            s = "one of " + ", ".join(repr(c) for c in self.choices)
        elif self.kind in ("int", "float"):
            what = "an integer" if self.kind == "int" else "a number"
            if self.lo is not None and self.hi is not None:
                s = f"{what} in {'(' if self.lo_open else '['}{_n(self.lo)}, {_n(self.hi)}{')' if self.hi_open else ']'}"
            elif self.lo is not None:
                s = f"{what} {'>' if self.lo_open else '>='} {_n(self.lo)}"
            elif self.hi is not None:
                s = f"{what} {'<' if self.hi_open else '<='} {_n(self.hi)}"
            else:
                s = what
        elif self.kind == "list":
            s = "a list" + (f" of {self.length}" if self.length else "")
            if self.item is not None:
                s += f" of {self.item.allowed().removeprefix('a ').removeprefix('an ')}s"
        elif self.kind == "bool":
            s = "true or false"
        elif self.kind == "str":
            s = "a string"
        elif self.kind == "node":
            s = "a mapping"
        else:
            s = "any value"
        if self.or_node:
            s += " (or a _target_ node)"
        return s + (" or null" if self.optional else "")

    def problem(self, v: Any) -> bool:
        """True when ``v`` does not fit."""
        if v is None:
            return not self.optional
        if self.or_node and isinstance(v, (dict, DictConfig)):
            return False
        if self.choices is not None:
            return v not in self.choices
        k = self.kind
        if k == "bool":
            return not isinstance(v, bool)
        if k == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                return True
            return self._out_of_range(v)
        if k == "float":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                return True
            return self._out_of_range(float(v))
        if k == "str":
            return not isinstance(v, str)
        if k == "list":
            if not isinstance(v, (list, tuple, ListConfig)):
                return True
            if self.length is not None and len(v) != self.length:
                return True
            return self.item is not None and any(self.item.problem(x) for x in v)
        if k == "node":
            return not isinstance(v, (dict, DictConfig))
        return False

    def _out_of_range(self, x: float) -> bool:
        if self.lo is not None and (x < self.lo or (self.lo_open and x == self.lo)):
            return True
        if self.hi is not None and (x > self.hi or (self.hi_open and x == self.hi)):
            return True
        return False


def _n(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


def Int(lo=None, hi=None, **kw) -> Spec:  # noqa: N802 - reads like a type in the tables below
    return Spec("int", lo=lo, hi=hi, **kw)


def Float(lo=None, hi=None, **kw) -> Spec:  # noqa: N802
    return Spec("float", lo=lo, hi=hi, **kw)


def Choice(*choices, optional=False) -> Spec:  # noqa: N802
    return Spec("any", choices=tuple(choices), optional=optional)


STR, BOOL, ANY = Spec("str"), Spec("bool"), Spec("any")
OPT_STR = Spec("str", optional=True)
UNIT = Float(0, 1)  # thresholds and shares
RATIO = Float(0, 1, lo_open=True)  # zone ratios: (0, 1]
BGR = Spec("list", item=Int(0, 255), length=3)


def top_schema() -> dict[str, Any]:
    """The keys of conf/config.yaml and of the non-_target_ groups (dataset, alarm). Nested dicts are sections."""
    from tea.data.synth.gt import ROBOTS
    from tea.evaluate import PROTOCOLS
    from tea.loop import MODES
    from tea.tea_module import ALARM_RULES, BOTH_POLICIES, UNLISTED_POLICIES
    from tea.types import AGENT_ACTIONS, SCENES

    return {
        "name": STR,
        "out_dir": STR,
        "sweep_name": STR,
        "seed": Int(),
        "mode": Choice(*MODES),
        "protocol": Choice(*sorted(PROTOCOLS)),
        "workers": Int(1),
        "resume": BOOL,
        "progress": BOOL,
        "cache": {"enabled": BOOL, "dir": STR},
        "generation": {
            "temperature": Float(0),
            "max_tokens": Int(1),
            "top_p": Float(0, 1, lo_open=True, optional=True),
            "seed": Int(optional=True),
        },
        "planner": {"max_attempts": Int(1)},
        "decider": {
            "max_attempts": Int(1),
            "fallback_action": Choice(*AGENT_ACTIONS, optional=True),
            "premature_stop": Choice("reask", "allow"),
        },
        "tea": {
            "tau_a": UNIT,
            "c_u": BGR,
            "c_plus": BGR,
            "c_minus": BGR,
            "alpha": UNIT,
            "robot_identity": STR,
            "t_z": RATIO,
            "b_z": RATIO,
            "h_z": RATIO,
            "unlisted": Choice(*UNLISTED_POLICIES),
            "in_both": Choice(*BOTH_POLICIES),
            "draw_zone_in_map": BOOL,
            "max_attempts": Int(1),
        },
        "alarm": {"rule": Choice(*ALARM_RULES), "tau_plus": UNIT, "tau_minus": UNIT},
        "metrics": {"gt_robot": Choice(*ROBOTS)},
        "evidence": {"save": Choice("alarm", "tea", "none"), "max_per_episode": Int(0)},
        "preflight": {"enabled": BOOL, "check_server": BOOL, "timeout_s": Float(0, lo_open=True)},
        "dataset": {
            "root": Spec("str", or_node=True),
            "scenes": Spec("list", item=Choice(*SCENES), optional=True),
            "ids": Spec("list", item=STR, optional=True),
            "limit": Int(1, optional=True),
            "ground_file": OPT_STR,
        },
    }


_OPENAI = {
    "model": STR,
    "base_url": OPT_STR,
    "api_key_env": OPT_STR,
    "timeout_s": Float(0, lo_open=True),
    "max_retries": Int(0),
    "backoff_s": Float(0),
    "backoff_max_s": Float(0),
    "backoff_jitter": Float(0),
    "image_format": Choice("png", "jpeg", "jpg"),
    "jpeg_quality": Int(1, 100),
    "image_detail": Choice("low", "high", "auto", optional=True),
    "max_tokens_field": STR,
    "extra_body": Spec("node", optional=True),
    "batch_concurrency": Int(1),
    "name": OPT_STR,
}
_DTYPES = ("auto", "bfloat16", "float16", "float32", "bf16", "fp16", "fp32")
LEAF_SPECS: dict[str, dict[str, Spec]] = {
    "tea.vlm.openai_backend.OpenAIChatModel": _OPENAI,
    "tea.vlm.hf.HFChatModel": {
        "model": STR,
        "revision": OPT_STR,
        "dtype": Choice(*_DTYPES),
        "attn_implementation": Choice("sdpa", "flash_attention_2", "flash_attention_3", "eager", optional=True),
        "batch_size": Int(1),
        "min_pixels": Int(1, optional=True),
        "max_pixels": Int(1, optional=True),
        "trust_remote_code": BOOL,
        "allow_download": BOOL,
    },
    "tea.vlm.heuristic.HeuristicVLM": {"noise": Float(0), "analysis_width": Int(16), "horizon": UNIT},
    "tea.segment.sam2.Sam2Segmenter": {
        "dtype": Choice(*_DTYPES),
        "allow_download": BOOL,
        "points_per_side": Int(1),
        "points_per_batch": Int(1),
        "pred_iou_thresh": UNIT,
        "stability_score_thresh": UNIT,
        "box_nms_thresh": UNIT,
        "crop_n_layers": Int(0),
        "crop_nms_thresh": UNIT,
        "crop_overlap_ratio": Float(0, 1, hi_open=True),
        "crop_n_points_downscale_factor": Int(1),
        "min_mask_region_area": Int(0),
        "multimask_output": BOOL,
        "max_masks": Int(1, optional=True),
    },
    "tea.segment.superpixel.SuperpixelSegmenter": {
        "algorithm": Choice("slic", "slico", "mslic", "seeds"),
        "region_size": Int(1),
        "iterations": Int(1),
        "scale": RATIO,
        "min_region_frac": UNIT,
        "max_regions": Int(1, optional=True),
    },
    "tea.segment.zone.ZoneSegmenter": {"t_z": RATIO, "b_z": RATIO, "h_z": RATIO},
    "tea.agent.FixedAgent": {},  # action: checked below against the agent actions
    "tea.agent.AgriVLNAgent": {"tea": BOOL},
    "tea.track.WandbTracker": {"mode": Choice("online", "offline", "disabled", "shared")},
}
# keys the model registry takes out of a role's config before instantiation (tea.vlm.registry)
_REGISTRY_KEYS = ("cache_dir", "cache", "batching")  # taken out by tea.vlm.registry before instantiation
LEAF_GROUPS = ("vlm", "llm", "classifier", "segmenter", "agent", "tracker")


def _get(cfg: DictConfig, key: str) -> Any:
    """The resolved value at a dotted key, ``_MISSING`` when absent; an unresolvable value is a config error."""
    try:
        if OmegaConf.select(cfg, key, default=_MISSING, throw_on_resolution_failure=False) is _MISSING:
            return _MISSING
        return OmegaConf.select(cfg, key, throw_on_resolution_failure=True)
    except Exception as e:  # e.g. ${oc.env:...} without a default, a typo in an interpolation
        raise ConfigError(key, OmegaConf.select(cfg, key, throw_on_resolution_failure=False),
                          f"its value does not resolve ({type(e).__name__}: {str(e).splitlines()[0]})") from None


def _plain(v: Any) -> Any:
    if isinstance(v, (DictConfig, ListConfig)):
        return OmegaConf.to_container(v, resolve=True)
    return v


def _check_section(cfg: DictConfig, prefix: str, schema: Mapping[str, Any], out: list[ConfigError]) -> None:
    for k, spec in schema.items():
        key = f"{prefix}{k}"
        v = _get(cfg, key)
        if v is _MISSING:
            continue  # defaults come from code; a missing optional section is not an error
        if isinstance(spec, Mapping):
            if not isinstance(v, DictConfig):
                out.append(ConfigError(key, _plain(v), "a section with keys " + ", ".join(spec)))
                continue
            _check_section(cfg, key + ".", spec, out)
        elif spec.problem(v):
            out.append(ConfigError(key, _plain(v), spec.allowed()))


def _target_params(target: str) -> set[str] | None:
    """Keyword names the target's constructor takes; None when it takes **kwargs or cannot be imported cheaply."""
    if not target.startswith("tea."):
        return None
    mod, _, name = target.rpartition(".")
    try:
        obj = getattr(importlib.import_module(mod), name)
        sig = inspect.signature(obj)
    except Exception:
        return None  # preflight builds it and reports a failure there
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values()):
        return None
    return {p for p in sig.parameters if p != "self"}


def _check_leaf(cfg: DictConfig, group: str, out: list[ConfigError]) -> None:
    node = _get(cfg, group)
    if node is _MISSING or node is None:
        return
    if not isinstance(node, DictConfig):
        out.append(ConfigError(group, _plain(node), "a config group node"))
        return
    if "_target_" not in node:
        return  # llm/classifier "same": the VLM's config
    target = node._target_
    if not isinstance(target, str):
        out.append(ConfigError(f"{group}._target_", target, "a dotted class path"))
        return
    _check_section(cfg, group + ".", LEAF_SPECS.get(target, {}), out)
    if target == "tea.agent.FixedAgent":
        from tea.types import AGENT_ACTIONS

        a = _get(cfg, f"{group}.action")
        if a is not _MISSING and a not in AGENT_ACTIONS:
            out.append(ConfigError(f"{group}.action", a, "one of " + ", ".join(map(repr, AGENT_ACTIONS))))
    params = _target_params(target)
    if params is not None:
        extra = set(_REGISTRY_KEYS) if group in ("vlm", "llm", "classifier") else set()
        extra |= {"components"} if group == "agent" else set()
        for k in node:
            if str(k).startswith("_") or k in params or k in extra:
                continue
            out.append(ConfigError(f"{group}.{k}", _plain(node.get(k)),
                                   f"no such setting for {target} (known: {', '.join(sorted(params))})"))
    if target == "tea.vlm.hf.HFChatModel":
        lo, hi = _get(cfg, f"{group}.min_pixels"), _get(cfg, f"{group}.max_pixels")
        if isinstance(lo, int) and isinstance(hi, int) and lo > hi:
            out.append(ConfigError(f"{group}.min_pixels", lo, f"at most {group}.max_pixels ({hi})"))


def problems(cfg: DictConfig) -> list[ConfigError]:
    """Every schema violation of a composed config (empty: fine)."""
    out: list[ConfigError] = []
    _check_section(cfg, "", top_schema(), out)
    for group in LEAF_GROUPS:
        _check_leaf(cfg, group, out)
    root = _get(cfg, "dataset.root")
    if isinstance(root, DictConfig) and "_target_" in root:
        params = _target_params(str(root._target_))
        if params is not None:
            for k in root:
                if not str(k).startswith("_") and k not in params:
                    out.append(ConfigError(f"dataset.root.{k}", _plain(root.get(k)), f"no such setting for {root._target_}"))
        w = _get(cfg, "dataset.root.workers")
        if w is not _MISSING and Int(1).problem(w):
            out.append(ConfigError("dataset.root.workers", _plain(w), Int(1).allowed()))
    return out


def validate(cfg: DictConfig) -> None:
    """Raise the first ``ConfigError`` (its message counts the others)."""
    errs = problems(cfg)
    if errs:
        first = errs[0]
        raise ConfigError(first.key, first.value, first.allowed, more=len(errs) - 1)
