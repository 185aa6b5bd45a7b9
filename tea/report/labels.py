"""Reader-facing names of runs: "TEA-AgriVLN", "w/o segmentation", "tau+ = 0.3", not folder paths.

``label_for`` is pure (experiment, overrides, which keys vary -> a label); ``run_meta`` reads what it needs from a
run folder (run.json's Hydra choices and argv, job.json's overrides) and ``run_label`` combines the two. ``python -m tea.report.labels DIR...`` prints each folder's label.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

from tea.report.episodes import _json
from tea.runtime.settings import neutral_keys

# the paper's names for the experiment configs (tables 1 and 2)
EXPERIMENT_LABELS = {
    "tea_agrivln": "TEA-AgriVLN",
    "tea_no_seg": "w/o segmentation",
    "tea_no_cls": "w/o classification",
    "agrivln": "AgriVLN",
    "random": "Random",
    "fixed": "Fixed",
    "oracle": "Oracle",
}
# short names of often-swept keys; any other key is shown by its last dotted part
KEY_LABELS = {
    "alarm.tau_plus": "tau+",
    "alarm.tau_minus": "tau-",
    "alarm": "alarm",
    "segmenter": "segmenter",
    "classifier": "classifier",
    "vlm": "VLM",
    "llm": "LLM",
}
# overrides that choose where / how much / how a run goes, not what method it is: never part of a label. Every
# result-neutral key (declared NEUTRAL where its code is, tea.runtime.settings.neutral_keys) and these.
PLUMBING = ("hydra", "sweep", "dataset.root", "mode", "seed", "repeat", *sorted(neutral_keys()))
# plumbing still shown when it is what a sweep varies (a sweep over seeds is about seeds)
SWEPT_PLUMBING = ("seed",)


def value_label(v: Any) -> str:
    """Floats to 3 significant digits (Optuna samples carry 17), everything else as written."""
    s = str(v)
    try:
        f = float(s)
    except ValueError:
        return s
    if "." not in s and "e" not in s.lower():
        return s
    return f"{f:.3g}"


def _plumbing(key: str) -> bool:
    key = key.lstrip("+~")
    return any(key == p or key.startswith(p + ".") for p in PLUMBING)


def override_label(key: str, value: Any) -> str:
    key = key.lstrip("+~")
    name = KEY_LABELS.get(key, key.rsplit(".", 1)[-1])
    return f"{name} = {value_label(value)}"


def label_for(experiment: str | None, overrides: Mapping[str, Any] | None = None,
              vary: Sequence[str] | None = None) -> str:
    """The label of one run. ``overrides``: key -> value of its command line (or sweep job); ``vary``: the keys
    that differ between the runs shown together (None: a run on its own, labelled by its method overrides).
    The experiment's name leads unless the runs share it and something else tells them apart."""
    overrides = {k.lstrip("+~"): v for k, v in (overrides or {}).items()}
    # only result-changing keys (and a swept seed): "progress = False" tells no reader anything
    keys = [k for k in (overrides if vary is None else vary) if k in overrides and k != "experiment"
            and (not _plumbing(k) or (vary is not None and k.lstrip("+~") in SWEPT_PLUMBING))]
    parts = [override_label(k, overrides[k]) for k in keys]
    if vary is None or "experiment" in vary or not parts:
        exp = overrides.get("experiment", experiment)
        exp = str(exp) if exp is not None else ""
        parts.insert(0, EXPERIMENT_LABELS.get(exp, exp) or "run")
    return ", ".join(parts)


def _parse(o: str) -> tuple[str, str]:
    k, _, v = str(o).partition("=")
    return k.strip().lstrip("+~"), v.strip()


def run_meta(run_dir: Path | str) -> dict[str, Any]:
    """{"experiment", "overrides"} of a run folder. Overrides come from job.json (a sweep job), else run.json's
    argv; the experiment from run.json's Hydra choices, else the overrides, else the run's name prefix."""
    d = Path(run_dir)
    run = _json(d / "run.json") or {}
    job = _json(d / "job.json") or {}
    summary = _json(d / "summary.json") or {}
    raw = job.get("overrides")
    if not isinstance(raw, list):
        raw = [a for a in (run.get("argv") or []) if isinstance(a, str) and "=" in a and not a.startswith("-")]
    overrides = dict(_parse(o) for o in raw)
    exp = (run.get("choices") or {}).get("experiment") or overrides.get("experiment")
    if not exp:
        name = str(summary.get("name") or run.get("name") or d.name)
        prefix = name.split("-")[0]
        exp = prefix if prefix in EXPERIMENT_LABELS else None
    return {"experiment": exp, "overrides": overrides}


def run_label(run_dir: Path | str, vary: Sequence[str] | None = None) -> str:
    m = run_meta(run_dir)
    return label_for(m["experiment"], m["overrides"], vary)


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.labels") -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(f"usage: {prog} RUN_DIR...  (prints each run folder's label)", file=sys.stdout if args else sys.stderr)
        return 0 if args else 2
    rc = 0
    for a in args:
        p = Path(a)
        if not p.is_dir() or not any((p / f).is_file() for f in ("summary.json", "run.json", "job.json")):
            print(f"{p}: not a run folder (no summary.json / run.json / job.json)", file=sys.stderr)
            rc = 2
            continue
        print(f"{run_label(p)}\t{p}")
    return rc


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
