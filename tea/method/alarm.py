"""TEA stage three's alarm A (paper section "TEA Module", SPEC section 5.3): the rule that decides, from the
alarming zone's scores, whether the decision-maker must rethink.

A rule is any callable ``rule(x: AlarmInput) -> bool`` (the four shipped rules are small frozen dataclasses, their
thresholds their fields), selected like every other component: ``alarm: {_target_: ...}`` (conf/alarm/), or
``alarm._target_=mymod.cautious`` (docs/architecture.md, "An alarm rule"). ``make_rule`` binds the node's keys; the
paper's thresholds ``tau_plus`` / ``tau_minus`` reach only rules that declare them.
"""

from __future__ import annotations

import functools
import inspect
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Callable

import annotated_types as at

from tea.core import masks
from tea.core.types import FORWARD, STOP, TraversabilityMap

# a threshold on a share of the zone: [0, 1]
Threshold = Annotated[float, at.Ge(0), at.Le(1)]
# offered to every rule, passed to those that declare them (the paper's tau_+ and tau_-)
OFFERED = ("tau_plus", "tau_minus")


@dataclass(frozen=True)
class AlarmInput:
    """What a rule sees at one TEA step (rules are asked only for a decided ``[FORWARD]`` or ``[STOP]``).

    ``action``: the decided action a (``"[FORWARD]"`` / ``"[STOP]"``); ``s_plus`` / ``s_minus``: S+ / S-, the shares
    of Z covered by the union of the G+ / G- masks (rounded as ``tea.round_to`` says); ``tmap``: the traversability
    map (its ``segments``, G+ = ``positive``, G- = ``negative``, 1-based; ``tmap.union(numbers, shape)`` gives a
    bool mask), None where a rule judges the synthetic ground truth (``tea.eval.tea_metrics``); ``zone``: Z as COCO
    RLE (``tea.core.masks.decode(zone)`` -> bool (h, w)), None where no mask was kept; ``tick``: the step k
    (t = 0.2 k s), None outside an episode.
    """

    action: str | None
    s_plus: float
    s_minus: float
    tmap: TraversabilityMap | None = None
    zone: masks.RLE | None = None
    tick: int | None = None


AlarmRule = Callable[[AlarmInput], bool]


@dataclass(frozen=True)
class Bidirectional:
    """The paper's rule A(S+, S-): a decided [FORWARD] alarms iff S- > tau_-; a decided [STOP] iff S+ > tau_+ and
    S- < tau_- (strict inequalities as written)."""

    tau_plus: Threshold = 0.5
    tau_minus: Threshold = 0.1

    def __call__(self, x: AlarmInput) -> bool:
        if x.action == FORWARD:
            return x.s_minus > self.tau_minus
        if x.action == STOP:
            return x.s_plus > self.tau_plus and x.s_minus < self.tau_minus
        return False


@dataclass(frozen=True)
class ForwardOnly(Bidirectional):
    """The paper's [FORWARD] half alone: a [STOP] never alarms."""

    def __call__(self, x: AlarmInput) -> bool:
        return x.action == FORWARD and super().__call__(x)


@dataclass(frozen=True)
class StopOnly(Bidirectional):
    """The paper's [STOP] half alone: a [FORWARD] never alarms."""

    def __call__(self, x: AlarmInput) -> bool:
        return x.action == STOP and super().__call__(x)


@dataclass(frozen=True)
class Never:
    """No alarm: TEA runs (its map and scores are recorded) but never asks for a rethink."""

    def __call__(self, x: AlarmInput) -> bool:
        return False


def rule_parameters(target: Any) -> list[tuple[str, Any]]:
    """(name, annotation) of what a rule takes from its config node: a class's constructor parameters, or a
    function's parameters after the first (the ``AlarmInput``)."""
    fn = target.__init__ if inspect.isclass(target) else target
    try:
        hints = typing.get_type_hints(fn, include_extras=True)
    except Exception:
        hints = {}
    params = [p for p in inspect.signature(target).parameters.values()
              if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    if not inspect.isclass(target):
        params = params[1:]
    return [(p.name, hints.get(p.name, Any)) for p in params]


def make_rule(target: Any, params: dict[str, Any]) -> AlarmRule:
    """The rule ``target`` with the config's ``params``: a class constructed with them, a function bound to them.
    The offered thresholds (``OFFERED``) a rule does not declare are left out."""
    declared = {n for n, _ in rule_parameters(target)}
    params = {k: v for k, v in params.items() if k in declared or k not in OFFERED}
    if inspect.isclass(target):
        return target(**params)
    return functools.partial(target, **params) if params else target
