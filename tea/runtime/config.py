"""The config's schema, made from the code it configures and checked right after composition (before anything is
built): a mistake stops the run with one line naming the key, the value and what is allowed.

Each section is a pydantic model built from the code that consumes it (``tea.runtime.settings``): a ``_target_``
node's from its target's parameters (``alarm``: its rule's, plus the thresholds ``OFFERED`` to every rule), the fixed
sections from ``SECTIONS``, the top-level leaves from ``RunSettings``; so a new parameter is checked the moment it
exists. Annotations give the types (scalars strict: ``"1"`` is no integer, ``1`` no boolean), the ranges
(``tea.core.params``) and the choices (``Literal``); nothing here names a parameter.

Why pydantic and not Hydra structured configs: OmegaConf's types have no ranges or choices, its errors are
multi-line tracebacks raised during composition, and per-backend ``_target_`` nodes would need a schema file per
option beside the YAML. ``run_hydra`` turns Hydra's own refusals (an override of a key not in the config, an
unknown group option, a plugin not installed) into the same one-line error.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import os
import re
import sys
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import annotated_types as at
from omegaconf import DictConfig, ListConfig, OmegaConf
from pydantic import AllowInfNan, BaseModel, ConfigDict, Strict, ValidationError, create_model

from tea.core.errors import ConfigError
from tea.core.params import Allowed, Neutral, dataclass_entries, flat_metadata
from tea.core.secrets import scrub
from tea.method.alarm import OFFERED, Threshold
from tea.runtime import naming
from tea.runtime.settings import (SECTIONS, TARGET_GROUPS, RunSettings, node_entries, section_entries, target_nodes,
                                  value_at)
from tea.runtime.shard import expand_shards

_NONE = type(None)
_HYDRA_KEYS = ("_target_", "_recursive_", "_convert_", "_partial_", "_args_")
_BOUNDS = (at.Ge, at.Gt, at.Le, at.Lt)


class UnknownKeyError(ConfigError):
    """A key no schema knows: names the closest known key."""

    def __init__(self, key: str, value: object, known: Iterable[str] = (), more: int = 0, hint: str | None = None):
        if hint is None:
            close = closest_key(key, known)
            hint = f"did you mean {close}?" if close else "no such setting"
        super().__init__(key, value, hint, more)
        extra = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
        self.args = (f"config error: unknown key {key} ({hint}){extra}",)


def closest_key(key: str, known: Iterable[str]) -> str | None:
    """The known key most like ``key``: the same name in another section first (``tau_plus`` ->
    ``alarm.tau_plus``), else the closest dotted key."""
    known = list(known)
    leaf = key.rsplit(".", 1)[-1]
    same_leaf = [k for k in known if k.rsplit(".", 1)[-1] == leaf and k != key]
    close = difflib.get_close_matches(key, same_leaf, n=1, cutoff=0.0) or \
        difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    return close[0] if close else None


# ----------------------------------------------------------------------------- types

def _strict(tp: Any, bounds: tuple = ()) -> Any:
    """The annotation as pydantic should check a config value: scalars strict, paths as strings, sequences as
    lists, callables and exceptions (only code passes those) left out; ``NEUTRAL`` dropped, and a range on a
    tuple, list or Optional applied to the numbers inside it (``bounds``)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is bool:
        return Annotated[bool, Strict()]
    if tp is int:
        return Annotated[(int, Strict(), *bounds)]
    if tp is float:
        return Annotated[(float, Strict(), AllowInfNan(False), *bounds)]
    if tp is str or tp in (Path, os.PathLike) or origin is os.PathLike:
        return Annotated[str, Strict()]
    if origin is Annotated:
        meta = [m for m in flat_metadata(tp.__metadata__) if not isinstance(m, Neutral)]
        if args[0] not in (int, float):  # bounds of the numbers inside (c_u: 3 channels, each in [0, 255])
            bounds += tuple(m for m in meta if isinstance(m, _BOUNDS))
            meta = [m for m in meta if not isinstance(m, _BOUNDS)]
        inner = _strict(args[0], bounds)
        return Annotated[(inner, *meta)] if meta else inner
    if origin in (Union, types.UnionType):
        kept = [a for a in args if not _code_only(a)]
        return Union[tuple(dict.fromkeys(_strict(a, bounds) for a in kept))]
    if origin in (list, Sequence, Iterable, tuple) and args:
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            return tuple[tuple(_strict(a, bounds) for a in args)]
        return list[_strict(args[0], bounds)]
    if origin in (dict, Mapping):
        return dict[str, Any] if not args else dict[_strict(args[0]), args[1] if args[1] is Any else _strict(args[1])]
    return tp


def _code_only(tp: Any) -> bool:
    return (isinstance(tp, type) and issubclass(tp, BaseException)) or typing.get_origin(tp) is Callable \
        or tp is Callable


def allowed(tp: Any) -> str:
    """What ``tp`` allows, in words: 'an integer >= 1', 'one of 'a', 'b'', 'a list of 3 integers in [0, 255]'."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Annotated:
        meta = flat_metadata(tp.__metadata__)
        for m in meta:
            if isinstance(m, Allowed):
                return str(m)
        return allowed(args[0]) + _range(meta)
    if origin in (Union, types.UnionType):
        parts = [allowed(a) for a in args if a is not _NONE]
        return " or ".join(parts) + (" or null" if _NONE in args else "")
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin is list:
        return "a list of " + _plural(allowed(args[0]))
    if origin is tuple:  # a fixed length (_strict made tuple[X, ...] a list)
        return f"a list of {len(args)} " + _plural(allowed(args[0]))
    if origin is dict or tp is dict:
        return "a mapping"
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return "a section with keys " + ", ".join(tp.model_fields)
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string", _NONE: "null"}.get(
        tp, getattr(tp, "__name__", str(tp)))


def _range(meta: tuple) -> str:
    lo = next((m for m in meta if isinstance(m, (at.Ge, at.Gt))), None)
    hi = next((m for m in meta if isinstance(m, (at.Le, at.Lt))), None)
    a, b = (None if lo is None else _num(getattr(lo, "ge", getattr(lo, "gt", 0)))), \
        (None if hi is None else _num(getattr(hi, "le", getattr(hi, "lt", 0))))
    if lo is not None and hi is not None:
        return f" in {'[' if isinstance(lo, at.Ge) else '('}{a}, {b}{']' if isinstance(hi, at.Le) else ')'}"
    if lo is not None:
        return f" {'>=' if isinstance(lo, at.Ge) else '>'} {a}"
    return "" if hi is None else f" {'<=' if isinstance(hi, at.Le) else '<'} {b}"


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


def _plural(s: str) -> str:
    for one, many in (("an integer", "integers"), ("a number", "numbers"), ("a string", "strings"),
                      ("true or false", "booleans")):
        if s.startswith(one):
            return many + s[len(one):]
    return "values, each " + s


# ----------------------------------------------------------------------------- sections from the code

def _fields(entries: Iterable[tuple[str, Any]]) -> dict:
    """pydantic field definitions from (name, annotation) pairs, the annotations' ranges and choices included; a
    dataclass-typed entry is a subsection. Every field defaults to None, unchecked: a key the config leaves out
    takes the code's default."""
    out: dict[str, Any] = {}
    for name, tp in entries:
        section = _section_type(tp)
        out[name] = (_model(name, _fields(dataclass_entries(section))) if section is not None else _strict(tp), None)
    return out


def _section_type(tp: Any) -> type | None:
    if typing.get_origin(tp) is Annotated:
        tp = typing.get_args(tp)[0]
    return tp if isinstance(tp, type) and dataclasses.is_dataclass(tp) else None


def _model(name: str, fields: dict) -> type[BaseModel]:
    m = create_model(name, __config__=ConfigDict(extra="forbid", arbitrary_types_allowed=True), **fields)
    m.__tea_types__ = {k: v[0] for k, v in fields.items()}
    return m


@functools.cache
def node_model(key: str, target: str) -> type[BaseModel] | None:
    """The model of the ``_target_`` node at ``key``: its target's parameters (``alarm``: the rule's, plus the
    thresholds ``tea.method.alarm.OFFERED`` to every rule, in [0, 1]); None when the target does not import
    (pre-flight builds it and reports that failure there) or takes anything (``**kwargs``: it checks)."""
    found = node_entries(key, target)
    if found is None:
        return None
    if key == "alarm":
        found = found + [(k, Threshold) for k in OFFERED if k not in {n for n, _ in found}]
    return _model(target.rpartition(".")[2], _fields(found))


@functools.cache
def root_model() -> type[BaseModel]:
    """conf/config.yaml's sections, from the code that takes them (``tea.runtime.settings``); the _target_ groups
    are checked apart."""
    top = _fields((n, t) for n, t in dataclass_entries(RunSettings) if n not in TARGET_GROUPS)
    for section in SECTIONS:
        top[section] = (_model(section, _fields(section_entries(section))), None)
    top |= {g: (Union[dict[str, Any], None], None) for g in TARGET_GROUPS}  # checked by node_model
    return _model("config", top)


# ----------------------------------------------------------------------------- checking

def _resolved(cfg: DictConfig) -> dict[str, Any]:
    """The config as plain values; an unresolvable value is a config error naming its key."""
    try:
        return OmegaConf.to_container(cfg, resolve=True)
    except Exception:
        pass
    for key in leaf_keys(cfg):
        try:
            OmegaConf.select(cfg, key, throw_on_resolution_failure=True)
        except Exception as e:  # e.g. ${oc.env:...} without a default, a typo in an interpolation
            raw = OmegaConf.select(cfg, key, throw_on_resolution_failure=False)
            raise ConfigError(key, raw, f"its value does not resolve ({type(e).__name__}: {str(e).splitlines()[0]})") \
                from None
    return OmegaConf.to_container(cfg, resolve=True)


def leaf_keys(cfg: Any, prefix: str = "") -> list[str]:
    """Dotted keys of every leaf (a list is one leaf; an empty mapping has none)."""
    out: list[str] = []
    items = cfg.items_ex(resolve=False) if isinstance(cfg, DictConfig) else cfg.items()
    for k, v in items:
        key = f"{prefix}{k}"
        if isinstance(v, (DictConfig, dict)) and not (isinstance(v, DictConfig) and v._is_none()):
            out += leaf_keys(v, key + ".")
        else:
            out.append(key)
    return out


def _errors(model: type[BaseModel], data: dict, prefix: str, known: list[str]) -> list[ConfigError]:
    try:
        model.model_validate(data)
        return []
    except ValidationError as e:
        raw = e.errors()
    out, seen = [], set()
    for err in raw:
        m, path, tp = model, [], None
        loc = list(err["loc"])
        while loc:  # walk the models; the key is the deepest model field (or mapping key), never a list index
            part = loc[0]
            if isinstance(m, type) and issubclass(m, BaseModel) and part in m.__tea_types__:
                tp = m = m.__tea_types__[part]
            elif typing.get_origin(m) is dict and isinstance(part, str) and loc[1:2] != ["[key]"]:
                tp = m = typing.get_args(m)[1]  # a mapping's value (sim.run_suffix.closed_loop)
            else:
                break
            path.append(str(part))
            loc.pop(0)
        key = prefix + ".".join(path)
        if err["type"] == "extra_forbidden":
            key = prefix + ".".join(map(str, err["loc"]))
            if key not in seen:
                seen.add(key)
                out.append(UnknownKeyError(key, _plain_value(err.get("input")), known))
            continue
        if key in seen:
            continue
        seen.add(key)
        out.append(ConfigError(key, value_at(data, path), allowed(tp) if tp is not None else err["msg"]))
    return out


def _plain_value(v: Any) -> Any:
    return OmegaConf.to_container(v) if isinstance(v, (DictConfig, ListConfig)) else v


def known_keys(plain: Mapping[str, Any]) -> list[str]:
    """Every key the schema knows for this config (its selected _target_ nodes' parameters included)."""
    def walk(m: type[BaseModel], prefix: str) -> list[str]:
        out = []
        for k, tp in m.__tea_types__.items():
            if isinstance(tp, type) and issubclass(tp, BaseModel):
                out += walk(tp, f"{prefix}{k}.")
            out.append(f"{prefix}{k}")
        return out

    keys = walk(root_model(), "")
    for key, node in target_nodes(plain):
        tm = node_model(key, str(node["_target_"])) if isinstance(node.get("_target_"), str) else None
        if tm is not None:
            keys += walk(tm, key + ".")
    return keys


def problems(cfg: DictConfig | Mapping[str, Any]) -> list[ConfigError]:
    """Every schema violation of a composed config, or of its resolved plain form (empty: fine)."""
    plain = _resolved(cfg) if isinstance(cfg, DictConfig) else dict(cfg)
    plain.pop("hydra", None)
    known = known_keys(plain)
    out = _errors(root_model(), plain, "", known)
    for key, node in target_nodes(plain):
        target = node["_target_"]
        if not isinstance(target, str):
            out.append(ConfigError(f"{key}._target_", target, "a dotted class path"))
            continue
        tm = node_model(key, target)
        if tm is None:
            continue
        out += _errors(tm, {k: v for k, v in node.items() if k not in _HYDRA_KEYS}, key + ".", known)
        for flag in ("_recursive_", "_partial_"):  # Hydra's own instantiation flags
            if flag in node and not isinstance(node[flag], bool):
                out.append(ConfigError(f"{key}.{flag}", node[flag], "true or false"))
        if "_convert_" in node and node["_convert_"] not in ("none", "partial", "object", "all"):
            out.append(ConfigError(f"{key}._convert_", node["_convert_"], "one of 'none', 'partial', 'object', 'all'"))
    out += _cross_checks(plain)
    return out


def _cross_checks(plain: Mapping[str, Any]) -> list[ConfigError]:
    """Rules between two keys."""
    out = []
    fp = value_at(plain, ["sim", "footprint"]) or {}
    front, back = fp.get("front"), fp.get("back")
    if isinstance(front, (int, float)) and isinstance(back, (int, float)) and front + back <= 0:
        out.append(ConfigError("sim.footprint.back", back, "front + back > 0 (a footprint with a length)"))
    for g in ("vlm", "llm", "classifier"):
        node = plain.get(g)
        if isinstance(node, dict) and str(node.get("_target_", "")).endswith("HFChatModel"):
            lo, hi = node.get("min_pixels"), node.get("max_pixels")
            if isinstance(lo, int) and isinstance(hi, int) and lo > hi:
                out.append(ConfigError(f"{g}.min_pixels", lo, f"at most {g}.max_pixels ({hi})"))
    return out


def validate(cfg: DictConfig) -> None:
    """Raise the first ``ConfigError`` (its message counts the others)."""
    errs = problems(cfg)
    if errs:
        first, more = errs[0], len(errs) - 1
        if isinstance(first, UnknownKeyError):
            raise UnknownKeyError(first.key, first.value, more=more, hint=first.allowed)
        raise ConfigError(first.key, first.value, first.allowed, more=more)


# ----------------------------------------------------------------------------- Hydra's composition errors

def static_help(config_dir: str, config_name: str) -> str | None:
    """The app's ``--help`` text as Hydra prints it, read from its ``hydra/help`` file without composing the config;
    None when the template uses one of Hydra's $-placeholders (then Hydra renders it). Hydra's own rendering lists
    every config group first (~3.5 s of CPU) even for a template, like ours, that names none of them."""
    root = resources.files(config_dir[6:]) if config_dir.startswith("pkg://") else Path(config_dir)
    defaults = OmegaConf.create(root.joinpath(f"{config_name}.yaml").read_text(encoding="utf-8")).get("defaults", [])
    chosen = [d["override hydra/help"] for d in defaults if isinstance(d, DictConfig) and "override hydra/help" in d]
    if not chosen:
        return None
    text = root.joinpath("hydra", "help", f"{chosen[0]}.yaml").read_text(encoding="utf-8")
    template = OmegaConf.create({"hydra": {"help": OmegaConf.create(text)}}).hydra.help.template
    return None if "$" in template else template


def printed_static_help(config_dir: str, config_name: str) -> bool:
    """When the command line is ``--help`` (or ``-h``) alone, print ``static_help``'s text if there is one."""
    text = static_help(config_dir, config_name) if sys.argv[1:] in (["--help"], ["-h"]) else None
    if text is not None:
        print(text)
    return text is not None


def run_hydra(app: Callable[[], Any], config_dir: str, config_name: str = "config") -> Any:
    """Run a ``@hydra.main`` app; a composition error (an unknown key, an unknown group option) is one line and
    exit 2, as a schema error is. Hydra re-raises instead of printing only while HYDRA_FULL_ERROR is set."""
    from hydra.errors import ConfigCompositionException

    global _FULL_ERROR_SET
    naming.register_resolvers()  # the run's and the multirun's folder names (conf/config.yaml)
    _FULL_ERROR_SET = "HYDRA_FULL_ERROR" not in os.environ
    os.environ.setdefault("HYDRA_FULL_ERROR", "1")
    try:
        sys.argv[1:] = expand_shards(sys.argv[1:])  # shards=N: one multirun job per shard
    except ValueError as e:
        print(scrub(f"tea: {e}"), file=sys.stderr)
        raise SystemExit(2) from None
    if printed_static_help(config_dir, config_name):
        return None
    try:
        return app()
    except ConfigCompositionException as e:
        print(scrub(f"tea: {explain_compose_error(e, sys.argv[1:], config_dir, config_name)}"), file=sys.stderr)
        raise SystemExit(2) from None
    except OSError as e:  # Hydra making the run folder (hydra.run.dir) on a read-only or full disk, under a file
        if e.filename is None:
            raise
        print(scrub(f"tea: cannot write {e.filename}: {e.strerror or e}"), file=sys.stderr)
        raise SystemExit(1) from None


_FULL_ERROR_SET = False


def composed() -> None:
    """Called by the task once its config is composed: later errors are reported the way Hydra reports them."""
    global _FULL_ERROR_SET
    if _FULL_ERROR_SET:
        os.environ.pop("HYDRA_FULL_ERROR", None)
        _FULL_ERROR_SET = False


_OVERRIDE = re.compile(r"Could not override '([^']+)'")
_NO_OPTION = re.compile(r"Could not find '([^']+)/([^'/]+)'")


# Hydra plugins' config options -> the extra that installs the plugin (pyproject.toml)
PLUGIN_EXTRAS = {("sweeper", "optuna"): "sweep", ("launcher", "joblib"): "sweep",
                 ("launcher", "submitit_slurm"): "slurm", ("launcher", "submitit_local"): "slurm",
                 ("launcher", "tea_slurm"): "slurm", ("launcher", "ray"): "ray", ("launcher", "ray_aws"): "ray",
                 ("launcher", "tea_ray"): "ray"}
_PLUGIN_OPTION = re.compile(r"(?:find|load) 'hydra/(sweeper|launcher)/([^'/]+)'")


def explain_compose_error(e: Exception, argv: Sequence[str], config_dir: str, config_name: str = "config") -> str:
    msg = str(e)
    m = _PLUGIN_OPTION.search(msg)
    if m and (m.group(1), m.group(2)) in PLUGIN_EXTRAS:  # a sweeper / launcher whose plugin is not installed
        kind, option = m.group(1), m.group(2)
        extra = PLUGIN_EXTRAS[kind, option]
        outer = re.search(rf"In 'hydra/{kind}/([^'/]+)'", msg)  # tea_slurm, which builds on submitit_slurm
        option = outer.group(1) if outer else option
        return (f"hydra/{kind}={option} needs its Hydra plugin, not installed: pip install -e \".[{extra}]\" "
                f"(from a checkout; or pip install \"tea-agrivln[{extra}]\")")
    m = _OVERRIDE.search(msg)
    if m:
        key = m.group(1)
        overrides = [a for a in argv if "=" in a and not a.startswith("-")]
        value = next((a.split("=", 1)[1] for a in overrides if a.split("=", 1)[0].lstrip("+~") == key), None)
        rest = [a for a in overrides if a.split("=", 1)[0].lstrip("+~") != key]
        return str(UnknownKeyError(key, value, _known_after_compose(rest, config_dir, config_name)))
    m = _NO_OPTION.search(msg)
    if m:
        group, option = m.group(1), m.group(2)
        options = re.findall(r"^\t(\S+)$", msg, flags=re.M)
        return str(ConfigError(group, option, "one of " + ", ".join(map(repr, options)) if options else "an option "
                               f"in conf/{group}/"))
    return "config error: " + "; ".join(line.strip() for line in msg.splitlines() if line.strip())


def _known_after_compose(overrides: list[str], config_dir: str, config_name: str) -> list[str]:
    """The known keys of the config composed without the refused overrides (every key, on a second failure)."""
    from hydra import compose, initialize_config_dir, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    def init():
        GlobalHydra.instance().clear()
        if config_dir.startswith("pkg://"):
            return initialize_config_module(config_dir.removeprefix("pkg://"), version_base="1.3")
        return initialize_config_dir(str(Path(config_dir).resolve()), version_base="1.3")

    for _ in range(10):  # each refused override out, until the rest composes
        try:
            with init():
                cfg = compose(config_name=config_name, overrides=overrides)
            plain = OmegaConf.to_container(cfg, resolve=False)
            return sorted(set(known_keys(plain)) | set(leaf_keys(cfg)))
        except Exception as e:
            m = _OVERRIDE.search(str(e))
            if not m:
                break
            overrides = [a for a in overrides if a.split("=", 1)[0].lstrip("+~") != m.group(1)]
    return list(known_keys({}))
