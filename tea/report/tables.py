"""The paper's tables from run folders alone (their summary.json and run.json).

RUN_DIR may be a run folder (``results/<name>``) or a sweep folder (``results/sweeps/<sweep>``: every job in it).
Tables, in the paper's layout and row order:
  comparison  table 1: low (2 subtasks) / high (>= 3) / all, each SR, NE, ISR; swept parameters as columns
  ablation    table 2: the three TEA stages (tea_agrivln, tea_no_seg, tea_no_cls, agrivln)
  subtasks    table 3: per complexity, each method, and the paper's delta (w/o TEA - Ours)
  ground      table 4: per ground category (paved road, dirt, meadow, sparse plant)
  scene       table 5: per scene class (farm, greenhouse, forest, mountain, garden, village)
Every SR cell carries its Wilson 95 % interval and every NE cell its standard error (tea.score.stats); with
``--baseline`` the paired comparison (``paired``) comes first. ``--paper`` puts the paper's own numbers on a row
beside each of our runs that reproduces a paper row. Runs of the heuristic stand-in are marked "(stand-in)": they
test the pipeline, they are not a paper result.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from tea.core.types import GROUND_CATEGORIES, SCENES
from tea.score import stats
from tea.eval.results import episode_outcomes
from tea.score.protocol import fmt_rate, markdown_table
from tea.experiments.sweep import job_dirs, job_record, swept_keys
from tea.report.labels import PLUMBING, SWEPT_PLUMBING, _plumbing, label_for, override_label, run_meta
from tea.report.labels import EXPERIMENT_LABELS, value_label as _value
from tea.report.paper import (
    ABLATION_STAGES,
    EXPERIMENT_ROW,
    PAPER_ABLATIONS,
    PAPER_GROUND,
    PAPER_METHOD,
    PAPER_SCENE,
    PAPER_SUBTASKS,
    PAPER_TABLE1,
)

TABLES = ("comparison", "ablation", "subtasks", "ground", "scene")
GROUP_TITLES = {"low": "2", "high": ">= 3", "paved_road": "Paved Road", "dirt": "Dirt", "meadow": "Meadow",
                "sparse_plant": "Sparse Plant", **{s: s.capitalize() for s in SCENES}}
# table 1's row order; experiments the paper has no row for come after, in the order given
ABLATION_NAMES = {**EXPERIMENT_LABELS, "agrivln": PAPER_METHOD["agrivln"]}
PAPER_ORDER = ("random", "fixed", "agrivln", "tea_no_seg", "tea_no_cls", "tea_agrivln", "oracle")


class RunFolderError(ValueError):
    pass


class Est(float):
    """A table number with its uncertainty: ``lo`` / ``hi`` (an interval: SR's Wilson 95 %, a difference's paired
    bootstrap 95 %) or ``se`` (NE's standard error). Compares and computes as the plain float it is."""

    lo: float | None
    hi: float | None
    se: float | None
    sd: float | None  # between repeats (repeat=K: the value is their mean)

    def __new__(cls, value: float, lo: float | None = None, hi: float | None = None, se: float | None = None,
                sd: float | None = None):
        obj = super().__new__(cls, value)
        obj.lo, obj.hi, obj.se, obj.sd = lo, hi, se, sd
        return obj

    @property
    def half(self) -> float | None:
        """The +- of the printed cell: half the interval, else the standard error."""
        if self.lo is not None and self.hi is not None:
            return (self.hi - self.lo) / 2
        return self.se


def _est(agg: dict[str, Any], m: str) -> Any:
    v = agg.get(m)
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return v
    sd = agg.get(f"{m}_sd") if isinstance(agg.get(f"{m}_sd"), (int, float)) else None
    ci = agg.get("SR_ci")
    if m == "SR" and isinstance(ci, list) and len(ci) == 2 and all(isinstance(c, (int, float)) for c in ci):
        return Est(v, *ci, sd=sd)
    if m == "NE" and isinstance(agg.get("NE_se"), (int, float)):
        return Est(v, se=agg["NE_se"], sd=sd)
    return Est(v, sd=sd) if sd is not None else v


@dataclass
class Run:
    dir: Path
    label: str
    experiment: str | None
    summary: dict[str, Any]
    stand_in: bool = False
    sweep: str | None = None
    overrides: dict[str, str] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)  # its run.json

    @property
    def title(self) -> str:
        k = self.summary.get("repeats")
        return self.label + (f" ({k} repeats)" if isinstance(k, int) and k > 1 else "") + (
            " (stand-in)" if self.stand_in else "")

    @property
    def n(self) -> int | None:
        """Episodes the run's summary counts."""
        c = self.summary.get("count")
        return int(c) if isinstance(c, (int, float)) else None

    def metric(self, by: str, group: str, m: str) -> Any:
        """SR (an ``Est`` with its Wilson interval when the summary has it), NE (with its standard error), ISR."""
        if by == "total":
            return _est(self.summary, m)
        return _est(((self.summary.get("breakdown") or {}).get(by) or {}).get(group, {}), m)

    def count(self, by: str, group: str) -> int:
        return int(((self.summary.get("breakdown") or {}).get(by) or {}).get(group, {}).get("count") or 0)


@dataclass
class Table:
    name: str
    title: str
    header: list[str]
    rows: list[list[Any]]
    notes: list[str] = field(default_factory=list)
    # rows whose episode count differs from the most the table's comparable rows count (marked, with a note)
    marks: set[int] = field(default_factory=set)
    refs: dict[int, Run] = field(default_factory=dict)  # row index -> the run it shows (CSV: its folder, config hash)
    caption: str = ""  # what the +- of the cells means (LaTeX caption, under md tables)

    def display_rows(self, marker: str = "*") -> list[list[Any]]:
        """The rows with ``marker`` appended to the n cell of every marked row."""
        if not self.marks or "n" not in self.header:
            return self.rows
        j = self.header.index("n")
        return [[f"{c}{marker}" if k == j and i in self.marks else c for k, c in enumerate(r)]
                for i, r in enumerate(self.rows)]


# --------------------------------------------------------------------------- loading


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise RunFolderError(f"{path}: cannot read ({e.strerror})") from None
    except ValueError as e:
        raise RunFolderError(f"{path}: not valid JSON ({e})") from None


def load_run(d: Path, sweep: str | None = None, overrides: dict[str, str] | None = None,
             vary: Sequence[str] | None = None) -> Run:
    """One run folder; its label from its experiment and overrides (``vary``: the keys that tell the runs shown
    together apart, see tea.report.labels)."""

    d = Path(d)
    summary = _json(d / "summary.json")
    if not isinstance(summary, dict):
        raise RunFolderError(f"{d / 'summary.json'}: expected a JSON object")
    reps = summary.get("repeat_dirs")
    src = d / reps[0] if isinstance(reps, list) and reps else d  # repeat=K: the first repeat says what ran
    run = _json(src / "run.json") if (src / "run.json").is_file() else {}
    if not isinstance(run, dict):
        raise RunFolderError(f"{src / 'run.json'}: expected a JSON object")
    meta = run_meta(src)
    name = str(summary.get("name") or run.get("name") or d.name)
    exp = meta["experiment"] or name.split("-")[0]
    ov = dict(overrides if overrides is not None else meta["overrides"])
    return Run(d, label_for(exp, ov, vary), exp, summary, bool(summary.get("stand_in", run.get("stand_in"))), sweep, ov,
               run)


def load_runs(paths: Iterable[Path | str], on_error=None) -> list[Run]:
    """Run folders and sweep folders -> runs (a sweep's jobs in job order). A folder that is neither raises
    RunFolderError, or is passed to ``on_error(message)`` and skipped."""

    runs: list[Run] = []
    seen: set[Path] = set()
    for p in paths:
        p = Path(p)
        if p.resolve() in seen:  # the same folder twice (a glob and a name): one row
            continue
        seen.add(p.resolve())
        try:
            if (p / "summary.json").is_file():
                runs.append(load_run(p))
            elif p.is_dir() and job_dirs(p):
                jobs = [jd for jd in job_dirs(p) if (jd / "summary.json").is_file()]
                recs = [job_record(jd) for jd in jobs]
                vary = swept_keys(recs) if len(recs) > 1 else None
                for jd, rec in zip(jobs, recs):
                    if jd.resolve() in seen:
                        continue
                    seen.add(jd.resolve())
                    runs.append(load_run(jd, sweep=p.name, overrides=rec["overrides"], vary=vary))
            elif not p.exists():
                raise RunFolderError(f"{p}: no such folder")
            else:
                raise RunFolderError(f"{p}: no summary.json (not a finished run folder) and no sweep jobs in it")
        except RunFolderError as e:
            if on_error is None:
                raise
            on_error(str(e))
    _disambiguate(runs)
    return runs


def _disambiguate(runs: Sequence[Run]) -> None:
    """Runs that would share a label get what tells them apart: the method overrides that differ among them, else
    the sweep they belong to, else the folder's name (their episode counts are the tables' n column)."""

    groups: dict[str, list[Run]] = {}
    for r in runs:
        groups.setdefault(r.label, []).append(r)
    for label, same in groups.items():
        if len(same) < 2:
            continue
        keys = sorted({k for r in same for k in r.overrides if k != "experiment"
                       and not any(k == p or k.startswith(p + ".") for p in PLUMBING)})
        diff = [k for k in keys if len({r.overrides.get(k) for r in same}) > 1]
        for r in same:
            extra = [override_label(k, r.overrides[k]) for k in diff if k in r.overrides]
            r.label = f"{label}, {', '.join(extra)}" if extra else label
        if len({r.label for r in same}) < len(same) and len({r.sweep for r in same}) == len(same):
            for r in same:
                r.label = f"{r.label} [{r.sweep}]" if r.sweep else r.label
        if len({r.label for r in same}) < len(same):
            for r in same:
                r.label = f"{r.label} [{r.sweep + '/' if r.sweep else ''}{r.dir.name}]"


def paper_order(runs: Sequence[Run]) -> list[Run]:
    """Table 1's row order (random, fixed, AgriVLN, ablations, TEA-AgriVLN); the rest keep the given order."""
    rank = {e: i for i, e in enumerate(PAPER_ORDER)}
    return [r for _, r in sorted(enumerate(runs), key=lambda x: (rank.get(x[1].experiment, len(rank)), x[0]))]


# --------------------------------------------------------------------------- the tables


def _swept(runs: Sequence[Run]) -> list[str]:
    """The swept keys that change results (a grid that also varied ``progress`` gets no column for it)."""
    recs = [{"overrides": r.overrides} for r in runs if r.sweep]
    keys = swept_keys(recs) if recs else []
    return [k for k in keys if not _plumbing(k) or k.lstrip("+~") in SWEPT_PLUMBING]


def comparison(runs: Sequence[Run], paper: bool = False) -> Table:
    keys = [k for k in _swept(runs) if k != "experiment"]  # the method column names the experiment
    header = ["method", *keys] + [f"{g} {m}" for g in ("low", "high", "all") for m in ("SR", "NE", "ISR")] + ["n"]
    rows: list[list[Any]] = []
    refs: dict[int, Run] = {}
    ordered = paper_order(runs)
    for i, r in enumerate(ordered):
        refs[len(rows)] = r
        cells = [r.title, *[_value(r.overrides.get(k, "-")) for k in keys]]
        for g in ("low", "high"):
            cells += [r.metric("subtasks", g, m) if r.count("subtasks", g) else None for m in ("SR", "NE", "ISR")]
        cells += [r.metric("total", "all", m) for m in ("SR", "NE", "ISR")]
        rows.append(cells + [r.n])
        row = EXPERIMENT_ROW.get(r.experiment or "")
        last_of_kind = i + 1 == len(ordered) or ordered[i + 1].experiment != r.experiment
        if paper and row and last_of_kind:  # once per experiment, under its runs
            p = PAPER_TABLE1[row]
            rows.append([f"paper: {row}", *["" for _ in keys]]
                        + [x for g in ("low", "high", "all") for x in (*p[g], None)] + [None])
    return _mark_counts(Table("comparison", "Comparison (paper table 1): low = 2 subtasks, high = >= 3, all", header,
                              rows, ["ISR is not reported in the paper."] if paper else [], refs=refs, caption=CAPTION))


def ablation(runs: Sequence[Run], paper: bool = False) -> Table:
    header = ["method", "Segm.", "Clas.", "Alrm.", "SR", "NE", "ISR", "n"]
    rows: list[list[Any]] = []
    refs: dict[int, Run] = {}
    mark = {True: "yes", False: "no"}
    for exp in ABLATION_STAGES:
        for r in [r for r in runs if r.experiment == exp]:
            refs[len(rows)] = r
            rows.append([r.title, *[mark[x] for x in ABLATION_STAGES[exp]],
                         r.metric("total", "all", "SR"), r.metric("total", "all", "NE"), r.metric("total", "all", "ISR"), r.n])
        if paper and exp in PAPER_ABLATIONS and any(r.experiment == exp for r in runs):
            rows.append([f"paper: {ABLATION_NAMES[exp]}", *[mark[x] for x in ABLATION_STAGES[exp]], *PAPER_ABLATIONS[exp], None,
                         None])
    return _mark_counts(Table("ablation", "Ablation of the three TEA stages (paper table 2)", header, rows, refs=refs,
                              caption=CAPTION))


def _grouped(runs: Sequence[Run], by: str, groups: Sequence[str], paper_numbers: dict, paper: bool,
             title: str, name: str, delta: bool = False) -> Table:
    ordered = sorted(runs, key=lambda r: (0 if r.experiment == "tea_agrivln" else 1 if r.experiment == "agrivln" else 2))
    header = [name, "method", "SR", "NE", "ISR", "n"]
    rows: list[list[Any]] = []
    refs: dict[int, Run] = {}
    for g in groups:
        gt = GROUP_TITLES.get(g, g)
        for i, r in enumerate(ordered):
            n = r.count(by, g)
            refs[len(rows)] = r
            rows.append([gt, r.title, *(r.metric(by, g, m) if n else None for m in ("SR", "NE", "ISR")), n])
            last_of_kind = i + 1 == len(ordered) or ordered[i + 1].experiment != r.experiment
            if paper and last_of_kind and r.experiment in (paper_numbers.get(g) or {}):
                sr, ne = paper_numbers[g][r.experiment]
                rows.append([gt, f"paper: {PAPER_METHOD.get(r.experiment, r.experiment)}", sr, ne, None, None])
        ours = [r for r in ordered if r.experiment == "tea_agrivln"]
        base = [r for r in ordered if r.experiment == "agrivln"]
        if delta and len(ours) == 1 and len(base) == 1 and ours[0].count(by, g) and base[0].count(by, g):
            o, b = ours[0], base[0]
            pairs = [(b.metric(by, g, m), o.metric(by, g, m)) for m in ("SR", "NE", "ISR")]
            rows.append([gt, "delta (w/o TEA - Ours)", *(None if x is None or y is None else x - y for x, y in pairs),
                         None])
    return _mark_counts(Table(name, title, header, rows, refs=refs, caption=CAPTION), by_first=True)


def _mark_counts(t: Table, by_first: bool = False) -> Table:
    """Mark the rows of our runs that count fewer episodes than the most any comparable row counts (all rows, or
    those of the same group with ``by_first``), and say so under the table: n=2 beside n=12 is not a comparison."""
    j = t.header.index("n")
    groups: dict[Any, list[int]] = {}
    for i, r in enumerate(t.rows):
        if isinstance(r[j], int) and r[j] > 0:
            groups.setdefault(r[0] if by_first else None, []).append(i)
    for idx in groups.values():
        top = max(t.rows[i][j] for i in idx)
        t.marks |= {i for i in idx if t.rows[i][j] < top}
    if t.marks:
        counts = sorted({t.rows[i][j] for idx in groups.values() for i in idx})
        t.notes.append(f"* fewer episodes than the other rows{' of its group' if by_first else ''} "
                       f"(n = {', '.join(map(str, counts))} in this table): not directly comparable.")
    return t


def subtasks(runs: Sequence[Run], paper: bool = False) -> Table:
    return _grouped(runs, "subtasks", ("low", "high"), PAPER_SUBTASKS, paper,
                    "Task complexity (paper table 3): subtask count from the STL", "subtasks", delta=True)


def _groups(runs: Sequence[Run], by: str, canonical: Sequence[str]) -> list[str]:
    """The canonical groups in their order, then any other group a run's breakdown has (another place's)."""
    return list(canonical) + sorted({g for r in runs for g in ((r.summary.get("breakdown") or {}).get(by) or {})
                                     if g not in canonical and g != "all"})


def ground(runs: Sequence[Run], paper: bool = False) -> Table:
    return _grouped(runs, "ground", _groups(runs, "ground", GROUND_CATEGORIES), PAPER_GROUND, paper,
                    "Ground categories (paper table 4)", "ground")


def scene(runs: Sequence[Run], paper: bool = False) -> Table:
    return _grouped(runs, "scene", _groups(runs, "scene", SCENES), PAPER_SCENE, paper, "Scene classes (paper table 5)",
                    "scene")


PAIRED_HEADER = ["method", "n", "dropped", "SR base", "SR", "dSR", "b", "c", "McNemar p", "Holm p", "NE base", "NE",
                 "dNE", "MDD SR"]


class NothingToPair(RunFolderError):
    """A run and the baseline share no episode."""


def paired(runs: Sequence[Run], baseline: Run, paper: bool = False, n_boot: int = stats.N_BOOT,
           seed: int = stats.SEED) -> Table:
    """Each run against ``baseline`` on their common episodes (paired by episode id): SR and NE differences
    (run - baseline) with paired-bootstrap 95 % intervals, the discordant counts b (the run solves, the baseline
    does not) and c, the exact McNemar p, Holm-adjusted across the rows, and the minimum detectable SR difference
    (80 % power). ``paper``: a "sig." column, yes only when the Holm-adjusted p < 0.05. Raises NothingToPair."""
    others = [r for r in runs if r.dir.resolve() != baseline.dir.resolve()]
    for r in [baseline, *others]:
        if r.summary.get("repeat_dirs"):
            raise RunFolderError(f"{r.dir} holds {r.summary.get('repeats')} repeats: pair one of them "
                                 f"({r.dir / r.summary['repeat_dirs'][0]}) with the same repeat of the other run")
    base = episode_outcomes(baseline.dir)
    outs = [episode_outcomes(r.dir) for r in others]
    for r, o in zip(others, outs):
        if not set(o) & set(base):
            raise NothingToPair(f"{r.dir} and the baseline {baseline.dir} share no episode: nothing to pair")
    rows_stats = stats.compare(base, outs, n_boot=n_boot, seed=seed)
    header = PAIRED_HEADER + (["sig."] if paper else [])
    rows: list[list[Any]] = []
    refs: dict[int, Run] = {}
    for r, p in zip(others, rows_stats):
        refs[len(rows)] = r
        row = [r.title, p.n, p.dropped_base + p.dropped_run, p.sr_base, p.sr_run, Est(p.sr_diff, *p.sr_ci), p.b, p.c,
               p.p_mcnemar, p.p_holm, p.ne_base, p.ne_run, Est(p.ne_diff, *p.ne_ci), p.mdd]
        rows.append(row + (["yes" if (p.p_holm or 1.0) < stats.ALPHA else "no"] if paper else []))
    notes = [f"baseline: {baseline.title} ({baseline.dir}); d = run - baseline, on the episodes both finished "
             "(dropped: episodes only one of them has).",
             f"dSR, dNE: paired bootstrap 95% interval ({n_boot} resamples, seed {seed}); b: episodes the run solves "
             "and the baseline does not, c: the reverse; McNemar p: exact (binomial on b of b + c); Holm p: adjusted "
             f"across the {len(rows)} row(s).",
             "MDD SR: the smallest SR difference this comparison detects with 80% power at alpha 0.05 (paired, at the "
             "observed discordant rate (b + c) / n); '-' when no episode is discordant."]
    if paper:
        notes.append("sig.: yes only when the Holm-adjusted p < 0.05.")
    return Table("paired", f"Paired comparison against {baseline.title}", header, rows, notes, refs=refs,
                 caption="Differences with their paired bootstrap 95% interval: [lo, hi] (LaTeX: ± half of it).")


BUILDERS = {"comparison": comparison, "ablation": ablation, "subtasks": subtasks, "ground": ground, "scene": scene}


def build(runs: Sequence[Run], names: Sequence[str] = TABLES, paper: bool = False,
          baseline: Run | None = None) -> list[Table]:
    """The tables that have rows; with ``baseline``, the paired comparison first."""
    tables = [BUILDERS[n](runs, paper) for n in names if n != "paired"]
    if baseline is not None:
        tables.insert(0, paired(runs, baseline, paper))
    return [t for t in tables if t.rows]


# --------------------------------------------------------------------------- rendering


CAPTION = ("SR: success rate (0-1) ± half its Wilson 95% interval; NE: navigation error in metres ± its standard "
           "error; ISR: independent success rate (0-1). The CSV holds the interval bounds at full precision.")


def _kind(h: str) -> str:
    """The metric a column holds, from its header: SR, NE, ISR, p, diff or other."""
    last = h.split()[-1] if h else ""
    if h.startswith("dSR") or h.startswith("dNE"):
        return "d" + h[1:3]
    if last in ("SR", "ISR", "NE") or h in ("SR base", "NE base"):
        return h.split()[0] if h.endswith("base") else last
    if h.endswith(" p") or h == "p":
        return "p"
    return "other"


def _num(x: float, kind: str, tex: bool = False) -> str:
    if kind in ("SR", "ISR"):
        return fmt_rate(x)
    if kind in ("NE", "dNE"):
        return f"{x:.2f}"
    if kind == "dSR":
        return f"{x:+.3f}"
    if kind == "p":
        return ("$<$0.001" if tex else "<0.001") if x < 0.001 else f"{x:.3f}"
    return f"{x:.2f}"


def _cell(x: Any, kind: str = "other", tex: bool = False) -> str:
    """A cell for md / LaTeX / HTML: SR / ISR to 3 significant digits, NE to 2 decimals (the header says "m"),
    an ``Est`` as ``value +- half-width``."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        s = _num(x, kind, tex)
        half = x.half if isinstance(x, Est) else None
        if kind in ("dSR", "dNE") and not tex and half is not None and x.lo is not None:  # asymmetric: both bounds
            return f"{s} [{_num(x.lo, kind)}, {_num(x.hi, kind)}]"
        if half is not None:
            pm = r" $\pm$ " if tex else " ± "
            s += pm + (f"{half:.3f}" if kind == "dSR" else f"{half:.2f}")
        if isinstance(x, Est) and x.sd is not None:
            s += f" (sd {_num(x.sd, kind, tex)})"
        return s
    return str(x)


def _shown_header(h: str) -> str:
    """md / LaTeX headers carry NE's unit."""
    return f"{h} (m)" if _kind(h) in ("NE", "dNE") else h


def _md(t: Table) -> str:
    kinds = [_kind(h) for h in t.header]
    cells = [[_cell(c, k).replace("|", "\\|") for c, k in zip(row, kinds)] for row in t.display_rows()]
    out = [f"### {t.title}", "", markdown_table([_shown_header(h) for h in t.header], cells)]
    notes = t.notes + ([t.caption] if t.caption and _has_est(t) else []) + ([REPEAT_NOTE] if _has_sd(t) else [])
    return "\n".join(out + ([""] + notes if notes else []))


def _has_est(t: Table) -> bool:
    return any(isinstance(c, Est) for r in t.rows for c in r)


def _has_sd(t: Table) -> bool:
    return any(isinstance(c, Est) and c.sd is not None for r in t.rows for c in r)


REPEAT_NOTE = ("(K repeats): the mean over the repeats, ± half the repeats' mean within-run interval; "
               "(sd ...): the standard deviation between the repeats.")


_TEX = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
        "^": r"\textasciicircum{}", "\\": r"\textbackslash{}"}


def _tex_escape(s: str) -> str:
    s = "".join(_TEX.get(ch, ch) for ch in s).replace("±", r"$\pm$")
    return s.replace(">= 3", r"$\geq$ 3").replace("(stand-in)", r"(stand-in)$^\dagger$")


def _latex(t: Table) -> str:
    kinds = [_kind(h) for h in t.header]
    cols = "".join("c" if _numeric_col(t, h) else "l" for h in t.header)
    caption = t.title + (". " + t.caption if t.caption and _has_est(t) else "") + (" " + REPEAT_NOTE if _has_sd(t) else "")
    out = [r"\begin{table}[t]", r"\centering", rf"\caption{{{_tex_escape(caption)}}}", rf"\begin{{tabular}}{{{cols}}}",
           r"\toprule", " & ".join(rf"\textbf{{{_tex_escape(_shown_header(h))}}}" for h in t.header) + r" \\",
           r"\midrule"]
    for row in t.display_rows("\x00"):  # a placeholder: the marker must not be escaped
        cells = []
        for c, k in zip(row, kinds):
            if isinstance(c, float) and not isinstance(c, bool):
                s = _cell(c, k, tex=True)  # already LaTeX
            else:
                s = _tex_escape(_cell(c, k)).replace("\x00", r"$^{*}$")
            cells.append({"yes": r"\ding{51}", "no": r"\ding{55}"}.get(s, s) if t.name == "ablation" else s)
        out.append(" & ".join(cells) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}"]
    if any("(stand-in)" in str(c) for r in t.rows for c in r[:2]):
        out.append(r"\\[2pt]{\footnotesize $^\dagger$ heuristic stand-in models: not a paper result.}")
    if t.marks:
        out.append(r"\\[2pt]{\footnotesize $^{*}$ " + _tex_escape(t.notes[-1].lstrip("* ")) + "}")
    out.append(r"\end{table}")
    return "\n".join(out)


def _numeric_col(t: Table, h: str) -> bool:
    i = t.header.index(h)
    return all(r[i] is None or isinstance(r[i], (int, float)) for r in t.rows) and any(isinstance(r[i], (int, float)) for r in t.rows)


def _csv(t: Table) -> str:
    """Full precision; each column with intervals gets its bounds (``<col> lo``, ``<col> hi``) or standard error
    (``<col> se``) beside it; every row of a run ends with its folder and config hash (run.json)."""
    extra: list[list[str]] = []
    for j, h in enumerate(t.header):
        ests = [r[j] for r in t.rows if isinstance(r[j], Est)]
        cols = []
        if any(e.lo is not None for e in ests):
            cols += ["lo", "hi"]
        if any(e.se is not None for e in ests):
            cols += ["se"]
        if any(e.sd is not None for e in ests):
            cols += ["sd"]
        extra.append(cols)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", *[x for h, cols in zip(t.header, extra) for x in [h, *(f"{h} {c}" for c in cols)]],
                "run_dir", "config_hash"])
    for i, row in enumerate(t.rows):
        out = [t.name]
        for c, cols in zip(row, extra):
            out.append("" if c is None else repr(float(c)) if isinstance(c, Est) else c)
            for k in cols:
                v = getattr(c, k, None) if isinstance(c, Est) else None
                out.append("" if v is None else repr(float(v)))
        ref = t.refs.get(i)
        w.writerow(out + ([str(ref.dir), ref.meta.get("config_hash") or ""] if ref is not None else ["", ""]))
    return buf.getvalue()


def render_one(t: Table, fmt: str = "md") -> str:
    return {"md": _md, "latex": _latex, "csv": _csv}[fmt](t)


def render(tables: Table | Sequence[Table], fmt: str = "md") -> str:
    if isinstance(tables, Table):
        tables = [tables]
    sep = "\n" if fmt == "csv" else "\n\n"
    return sep.join(render_one(t, fmt).rstrip("\n") for t in tables) + "\n"


EXT = {"md": "md", "latex": "tex", "csv": "csv"}


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.tables") -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dirs", nargs="+", type=Path, help="run folders (summary.json) or sweep folders")
    ap.add_argument("--paper", action="store_true", help="the paper's numbers beside ours")
    ap.add_argument("--format", choices=list(EXT), default="md")
    ap.add_argument("--table", action="append", choices=TABLES, help="tables to build (default: all that have rows)")
    ap.add_argument("--out", type=Path, help="also write one file per table into this folder")
    ap.add_argument("--baseline", type=Path, help="a run folder: every other run is compared with it on the same "
                                                   "episodes (paired table: bootstrap intervals, McNemar, Holm)")
    a = ap.parse_args(argv)
    errors: list[str] = []
    runs = load_runs(a.run_dirs, on_error=errors.append)
    if not runs:  # one line per argument, each saying what is wrong with it
        for e in errors or ["no finished run folder among the arguments (each needs summary.json)"]:
            print(e, file=sys.stderr)
        return 2
    for e in errors:
        print(f"skipped: {e}", file=sys.stderr)
    try:
        baseline = _baseline(runs, a.baseline) if a.baseline else None
        tables = build(runs, a.table or TABLES, a.paper, baseline)
    except RunFolderError as e:
        print(e, file=sys.stderr)
        return 2
    print(render(tables, a.format), end="")
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        for t in tables:
            (a.out / f"{t.name}.{EXT[a.format]}").write_text(render_one(t, a.format) + "\n", encoding="utf-8")
        print(f"wrote {len(tables)} tables to {a.out}", file=sys.stderr)
    return 0


def _baseline(runs: list[Run], path: Path) -> Run:
    """The run of ``path`` among ``runs`` (added first when it is not one of them)."""
    for r in runs:
        if r.dir.resolve() == path.resolve():
            return r
    if not (path / "summary.json").is_file():
        raise RunFolderError(f"--baseline {path}: not a finished run folder (no summary.json)")
    base = load_run(path)
    runs.insert(0, base)
    _disambiguate(runs)
    return base


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
