"""One colour per method, the same in every figure: each paper experiment has its own fixed colour (matplotlib's
tab10, so TEA-AgriVLN is always blue and AgriVLN always orange); a run that is an experiment plus overrides
(``TEA-AgriVLN, tau+ = 0.3``) gets a spare colour, in the order the runs are given, once for all the figures drawn
together (a figure that leaves out some runs, like the alarm rates without the runs that have no TEA, keeps the
others' colours)."""

from __future__ import annotations

from typing import Any, Iterable

from tea.report.labels import EXPERIMENT_LABELS

EXPERIMENT_COLOURS = {
    "tea_agrivln": "#1f77b4", "agrivln": "#ff7f0e", "tea_no_seg": "#2ca02c", "tea_no_cls": "#d62728",
    "oracle": "#9467bd", "fixed": "#8c564b", "random": "#7f7f7f",
}
SPARE = ("#17becf", "#bcbd22", "#e377c2", "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94",
         "#f7b6d2", "#dbdb8d", "#9edae5")
FALLBACK = "#444444"


def method_colour(experiment: str | None, label: str, spare: dict[str, str] | None = None) -> str:
    """The colour of one method: its experiment's when the label is the plain experiment, else ``spare[label]``."""
    if experiment in EXPERIMENT_COLOURS and label == EXPERIMENT_LABELS.get(experiment, experiment):
        return EXPERIMENT_COLOURS[experiment]
    return (spare or {}).get(label, FALLBACK)


def colours(runs: Iterable[Any]) -> dict[str, str]:
    """label -> colour for runs with ``.experiment`` and ``.label`` (tea.report.tables.Run)."""
    out: dict[str, str] = {}
    spare = iter(SPARE)
    for r in runs:
        if r.label in out:
            continue
        colour = method_colour(r.experiment, r.label)
        if colour == FALLBACK:
            colour = next(spare, FALLBACK)
        out[r.label] = colour
    return out
