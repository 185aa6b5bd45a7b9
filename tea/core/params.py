"""What a parameter declares about itself, in its annotation, where the code that takes it is written:

    tau_a: Annotated[float, UNIT] = 0.02              # checked: a number in [0, 1]
    timeout_s: Annotated[float, POS, NEUTRAL] = 60.0  # checked, and it changes no episode's result
    unlisted: Literal[UNLISTED_POLICIES] = "unknown"   # a choice: one of the tuple's values

The config schema (``tea.runtime.config``) reads the ranges and choices from these annotations, and the run folder's
resume hash, the run folder name and the report's labels read ``NEUTRAL`` (``tea.runtime.settings.neutral_paths``),
so a parameter's rules live in one place: a new parameter is checked, and left out of the hash when neutral, with no
other file edited. A backend's reply-cache key reads ``CacheKey`` the same way (``cache_key``). Ranges are annotated_types metadata (pydantic applies them); a range on a tuple or list
annotation applies to each number in it (``Annotated[tuple[int, int, int], BYTE]``).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import typing
from collections.abc import Callable
from typing import Annotated, Any

import annotated_types as at

UNIT = at.Interval(ge=0, le=1)  # thresholds and shares
RATIO = at.Interval(gt=0, le=1)  # zone sizes: (0, 1]
POS = at.Gt(0)
NONNEG = at.Ge(0)
ONE_UP = at.Ge(1)
BYTE = at.Interval(ge=0, le=255)  # colour channels
PERCENT = at.Interval(ge=1, le=100)  # JPEG quality
TORCH_DTYPES = ("auto", "bfloat16", "float16", "float32", "bf16", "fp16", "fp32")


class Allowed(str):
    """``Annotated`` metadata: what an error message says is allowed, where the type alone would not say it well."""


class Neutral:
    """``Annotated`` metadata: a setting that changes no episode's result (how, where or how fast a run goes). A
    resumed run may differ in it, the config hash leaves it out, and it is never part of a run's folder name or
    label. Pydantic ignores it."""

    def __repr__(self) -> str:
        return "NEUTRAL"


NEUTRAL = Neutral()


def markers(tp: Any) -> tuple:
    """The ``Annotated`` metadata an annotation carries: on itself or, through ``Optional``, on its non-null part."""
    if typing.get_origin(tp) is Annotated:
        return (*tp.__metadata__, *markers(typing.get_args(tp)[0]))
    args = typing.get_args(tp)
    if type(None) in args:
        return tuple(m for a in args if a is not type(None) for m in markers(a))
    return ()


def is_neutral(tp: Any) -> bool:
    """Whether an annotation carries ``NEUTRAL`` (``markers``)."""
    return any(isinstance(m, Neutral) for m in markers(tp))


class CacheKey(str):
    """``Annotated`` metadata: how a cache key (``cache_key``: a backend's reply-cache identity, a segmenter's
    config key) holds a parameter that changes results (not ``NEUTRAL``). ``UNKEYED``: not at all (generation
    defaults are keyed as each request's ``GenerationConfig``, the name starts the key, accepted ``finish_reasons``
    only decide whether a reply is taken, where weights are looked up); ``KEYED_WHEN_SET``: only away from its
    default (at the default the request is what it was before the option existed, so cached replies stay valid).
    An unmarked one is always in the key."""


UNKEYED, KEYED_WHEN_SET = CacheKey("UNKEYED"), CacheKey("KEYED_WHEN_SET")
_ALWAYS = object()


@functools.cache
def keyed_parameters(cls: type) -> tuple[tuple[str, Any], ...]:
    """(name, default) of the constructor parameters of ``cls`` in its cache key; default ``_ALWAYS`` unless
    ``KEYED_WHEN_SET``."""
    defaults = inspect.signature(cls).parameters
    return tuple((name, defaults[name].default if KEYED_WHEN_SET in markers(tp) else _ALWAYS)
                 for name, tp in signature_entries(cls)[0] if not is_neutral(tp) and UNKEYED not in markers(tp))


def cache_key(obj: Any, **value: Any) -> dict[str, Any]:
    """Each keyed parameter of ``obj``'s class (``keyed_parameters``) -> the attribute of its name, or ``value``'s
    entry where the attribute is kept otherwise; a ``KEYED_WHEN_SET`` one only while away from its default."""
    return {p: value[p] if p in value else getattr(obj, p) for p, default in keyed_parameters(type(obj))
            if default is _ALWAYS or getattr(obj, p) != default}


def flat_metadata(meta: tuple) -> tuple:
    """``Annotated`` metadata with grouped constraints (``at.Interval``) spread into their parts (``at.Ge``, ...)."""
    return tuple(x for m in meta for x in (m if isinstance(m, at.GroupedMetadata) else (m,)))


def dataclass_entries(cls: type, only: typing.Iterable[str] | None = None, skip: typing.Iterable[str] = ()) -> list:
    """(name, annotation) of a dataclass's fields, their ``Annotated`` metadata kept."""
    hints = typing.get_type_hints(cls, include_extras=True)
    keep = set(only) if only is not None else None
    return [(f.name, hints[f.name]) for f in dataclasses.fields(cls)
            if (keep is None or f.name in keep) and f.name not in set(skip)]


def signature_entries(fn: Callable, skip: typing.Iterable[str] = ()) -> tuple[list, bool]:
    """(name, annotation) of ``fn``'s keyword parameters (a class's constructor's), their ``Annotated`` metadata
    kept, and whether it takes ``**kwargs``."""
    skip = set(skip)
    target = fn.__init__ if isinstance(fn, type) else fn
    hints = typing.get_type_hints(target, include_extras=True)
    out, var_kw = [], False
    for p in inspect.signature(fn).parameters.values():
        if p.kind is inspect.Parameter.VAR_KEYWORD:
            var_kw = True
        elif p.kind is not inspect.Parameter.VAR_POSITIONAL and p.name not in skip:
            out.append((p.name, hints.get(p.name, Any)))
    return out, var_kw
