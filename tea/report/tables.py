"""The paper's tables from run folders alone (their summary.json and run.json).

    python -m tea.report.tables RUN_DIR... [--paper] [--format md|latex|csv] [--table NAME ...] [--out DIR]

RUN_DIR may be a run folder (``results/<name>``) or a sweep folder (``results/sweeps/<sweep>``: every job in it).
Tables, in the paper's layout and row order:
  comparison  table 1: low (2 subtasks) / high (>= 3) / all, each SR, NE, ISR; swept parameters as columns
  ablation    table 2: the three TEA stages (tea_agrivln, tea_no_seg, tea_no_cls, agrivln)
  subtasks    table 3: per complexity, each method, and the paper's delta (w/o TEA - Ours)
  ground      table 4: per ground category (paved road, dirt, meadow, sparse plant)
  scene       table 5: per scene class (farm, greenhouse, forest, mountain, garden, village)
``--paper`` puts the paper's own numbers on a row beside each of our runs that reproduces a paper row. Runs of
the heuristic stand-in are marked "(stand-in)": they test the pipeline, they are not a paper result.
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
from tea.types import GROUND_CATEGORIES, SCENES

TABLES = ("comparison", "ablation", "subtasks", "ground", "scene")
GROUP_TITLES = {"low": "2", "high": ">= 3", "paved_road": "Paved Road", "dirt": "Dirt", "meadow": "Meadow",
                "sparse_plant": "Sparse Plant", **{s: s.capitalize() for s in SCENES}}
# table 1's row order; experiments the paper has no row for come after, in the order given
ABLATION_NAMES = {"tea_agrivln": "TEA-AgriVLN", "tea_no_seg": "w/o segmentation", "tea_no_cls": "w/o classification",
                  "agrivln": "w/o TEA"}
PAPER_ORDER = ("random", "fixed", "agrivln", "tea_no_seg", "tea_no_cls", "tea_agrivln", "oracle")


class RunFolderError(ValueError):
    pass


@dataclass
class Run:
    dir: Path
    label: str
    experiment: str | None
    summary: dict[str, Any]
    stand_in: bool = False
    sweep: str | None = None
    overrides: dict[str, str] = field(default_factory=dict)

    @property
    def title(self) -> str:
        return self.label + (" (stand-in)" if self.stand_in else "")

    def metric(self, by: str, group: str, m: str) -> Any:
        if by == "total":
            return self.summary.get(m)
        return ((self.summary.get("breakdown") or {}).get(by) or {}).get(group, {}).get(m)

    def count(self, by: str, group: str) -> int:
        return int(((self.summary.get("breakdown") or {}).get(by) or {}).get(group, {}).get("count") or 0)


@dataclass
class Table:
    name: str
    title: str
    header: list[str]
    rows: list[list[Any]]
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- loading


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise RunFolderError(f"{path}: cannot read ({e.strerror})") from None
    except ValueError as e:
        raise RunFolderError(f"{path}: not valid JSON ({e})") from None


def load_run(d: Path, sweep: str | None = None, overrides: dict[str, str] | None = None) -> Run:
    d = Path(d)
    summary = _json(d / "summary.json")
    if not isinstance(summary, dict):
        raise RunFolderError(f"{d / 'summary.json'}: expected a JSON object")
    run = _json(d / "run.json") if (d / "run.json").is_file() else {}
    name = str(summary.get("name") or run.get("name") or d.name)
    exp = (run.get("choices") or {}).get("experiment") or name.split("-")[0]
    label = f"{sweep}/{d.name}" if sweep else name
    return Run(d, label, exp, summary, bool(summary.get("stand_in", run.get("stand_in"))), sweep, dict(overrides or {}))


def load_runs(paths: Iterable[Path | str], on_error=None) -> list[Run]:
    """Run folders and sweep folders -> runs (a sweep's jobs in job order). A folder that is neither raises
    RunFolderError, or is passed to ``on_error(message)`` and skipped."""
    from tea.sweep import job_dirs, job_record

    runs: list[Run] = []
    for p in paths:
        p = Path(p)
        try:
            if (p / "summary.json").is_file():
                runs.append(load_run(p))
            elif p.is_dir() and job_dirs(p):
                for jd in job_dirs(p):
                    if (jd / "summary.json").is_file():
                        runs.append(load_run(jd, sweep=p.name, overrides=job_record(jd)["overrides"]))
            else:
                raise RunFolderError(f"{p}: no summary.json (not a finished run folder) and no sweep jobs in it")
        except RunFolderError as e:
            if on_error is None:
                raise
            on_error(str(e))
    return runs


def paper_order(runs: Sequence[Run]) -> list[Run]:
    """Table 1's row order (random, fixed, AgriVLN, ablations, TEA-AgriVLN); the rest keep the given order."""
    rank = {e: i for i, e in enumerate(PAPER_ORDER)}
    return [r for _, r in sorted(enumerate(runs), key=lambda x: (rank.get(x[1].experiment, len(rank)), x[0]))]


# --------------------------------------------------------------------------- the tables


def _swept(runs: Sequence[Run]) -> list[str]:
    from tea.sweep import swept_keys

    recs = [{"overrides": r.overrides} for r in runs if r.sweep]
    return swept_keys(recs) if recs else []


def comparison(runs: Sequence[Run], paper: bool = False) -> Table:
    keys = _swept(runs)
    header = ["method", *keys] + [f"{g} {m}" for g in ("low", "high", "all") for m in ("SR", "NE", "ISR")]
    rows = []
    ordered = paper_order(runs)
    for i, r in enumerate(ordered):
        cells = [r.title, *[r.overrides.get(k, "-") for k in keys]]
        for g in ("low", "high"):
            cells += [r.metric("subtasks", g, m) if r.count("subtasks", g) else None for m in ("SR", "NE", "ISR")]
        cells += [r.metric("total", "all", m) for m in ("SR", "NE", "ISR")]
        rows.append(cells)
        row = EXPERIMENT_ROW.get(r.experiment or "")
        last_of_kind = i + 1 == len(ordered) or ordered[i + 1].experiment != r.experiment
        if paper and row and last_of_kind:  # once per experiment, under its runs
            p = PAPER_TABLE1[row]
            rows.append([f"paper: {row}", *["" for _ in keys]]
                        + [x for g in ("low", "high", "all") for x in (*p[g], None)])
    return Table("comparison", "Comparison (paper table 1): low = 2 subtasks, high = >= 3, all", header, rows,
                 ["ISR is not reported in the paper."] if paper else [])


def ablation(runs: Sequence[Run], paper: bool = False) -> Table:
    header = ["method", "Segm.", "Clas.", "Alrm.", "SR", "NE", "ISR"]
    rows = []
    mark = {True: "yes", False: "no"}
    for exp in ABLATION_STAGES:
        for r in [r for r in runs if r.experiment == exp]:
            rows.append([r.title, *[mark[x] for x in ABLATION_STAGES[exp]],
                         r.metric("total", "all", "SR"), r.metric("total", "all", "NE"), r.metric("total", "all", "ISR")])
        if paper and exp in PAPER_ABLATIONS and any(r.experiment == exp for r in runs):
            rows.append([f"paper: {ABLATION_NAMES[exp]}", *[mark[x] for x in ABLATION_STAGES[exp]], *PAPER_ABLATIONS[exp], None])
    return Table("ablation", "Ablation of the three TEA stages (paper table 2)", header, rows)


def _grouped(runs: Sequence[Run], by: str, groups: Sequence[str], paper_numbers: dict, paper: bool,
             title: str, name: str, first: str, delta: bool = False) -> Table:
    ordered = sorted(runs, key=lambda r: (0 if r.experiment == "tea_agrivln" else 1 if r.experiment == "agrivln" else 2))
    header = [first, "method", "SR", "NE", "ISR", "n"]
    rows = []
    for g in groups:
        gt = GROUP_TITLES.get(g, g)
        for i, r in enumerate(ordered):
            n = r.count(by, g)
            rows.append([gt, r.title, *(r.metric(by, g, m) if n else None for m in ("SR", "NE", "ISR")), n])
            last_of_kind = i + 1 == len(ordered) or ordered[i + 1].experiment != r.experiment
            if paper and last_of_kind and r.experiment in (paper_numbers.get(g) or {}):
                sr, ne = paper_numbers[g][r.experiment]
                rows.append([gt, f"paper: {PAPER_METHOD.get(r.experiment, r.experiment)}", sr, ne, None, None])
        ours = [r for r in ordered if r.experiment == "tea_agrivln"]
        base = [r for r in ordered if r.experiment == "agrivln"]
        if delta and len(ours) == 1 and len(base) == 1 and ours[0].count(by, g) and base[0].count(by, g):
            o, b = ours[0], base[0]
            rows.append([gt, "delta (w/o TEA - Ours)",
                         *(_sub(b.metric(by, g, m), o.metric(by, g, m)) for m in ("SR", "NE", "ISR")), None])
    return Table(name, title, header, rows)


def _sub(a, b):
    return None if a is None or b is None else a - b


def subtasks(runs: Sequence[Run], paper: bool = False) -> Table:
    return _grouped(runs, "subtasks", ("low", "high"), PAPER_SUBTASKS, paper,
                    "Task complexity (paper table 3): subtask count from the STL", "subtasks", "subtasks", delta=True)


def ground(runs: Sequence[Run], paper: bool = False) -> Table:
    groups = list(GROUND_CATEGORIES) + sorted({g for r in runs for g in ((r.summary.get("breakdown") or {}).get("ground") or {})
                                                if g not in GROUND_CATEGORIES and g != "all"})
    return _grouped(runs, "ground", groups, PAPER_GROUND, paper, "Ground categories (paper table 4)", "ground", "ground")


def scene(runs: Sequence[Run], paper: bool = False) -> Table:
    return _grouped(runs, "scene", SCENES, PAPER_SCENE, paper, "Scene classes (paper table 5)", "scene", "scene")


BUILDERS = {"comparison": comparison, "ablation": ablation, "subtasks": subtasks, "ground": ground, "scene": scene}


def build(runs: Sequence[Run], names: Sequence[str] = TABLES, paper: bool = False) -> list[Table]:
    tables = [BUILDERS[n](runs, paper) for n in names]
    return [t for t in tables if t.rows]


# --------------------------------------------------------------------------- rendering


def _cell(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.2f}"
    return str(x)


def _md(t: Table) -> str:
    cells = [[_cell(c).replace("|", "\\|") for c in row] for row in t.rows]
    widths = [max(len(x) for x in col) for col in zip(t.header, *cells)]
    line = lambda cs: "| " + " | ".join(c.ljust(w) for c, w in zip(cs, widths)) + " |"  # noqa: E731
    out = [f"### {t.title}", "", line(t.header), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(r) for r in cells]
    return "\n".join(out + ([""] + t.notes if t.notes else []))


_TEX = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
        "^": r"\textasciicircum{}", "\\": r"\textbackslash{}"}


def _tex_escape(s: str) -> str:
    s = "".join(_TEX.get(ch, ch) for ch in s)
    return s.replace(">= 3", r"$\geq$ 3").replace("(stand-in)", r"(stand-in)$^\dagger$")


def _latex(t: Table) -> str:
    cols = "".join("c" if _numeric_col(t, h) else "l" for h in t.header)
    out = [r"\begin{table}[t]", r"\centering", rf"\caption{{{_tex_escape(t.title)}}}", rf"\begin{{tabular}}{{{cols}}}",
           r"\toprule", " & ".join(rf"\textbf{{{_tex_escape(h)}}}" for h in t.header) + r" \\", r"\midrule"]
    for row in t.rows:
        cells = []
        for c in row:
            s = _tex_escape(_cell(c))
            cells.append({"yes": r"\ding{51}", "no": r"\ding{55}"}.get(s, s) if t.name == "ablation" else s)
        out.append(" & ".join(cells) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}"]
    if any("(stand-in)" in str(c) for r in t.rows for c in r[:2]):
        out.append(r"\\[2pt]{\footnotesize $^\dagger$ heuristic stand-in models: not a paper result.}")
    out.append(r"\end{table}")
    return "\n".join(out)


def _numeric_col(t: Table, h: str) -> bool:
    i = t.header.index(h)
    return all(r[i] is None or isinstance(r[i], (int, float)) for r in t.rows) and any(isinstance(r[i], (int, float)) for r in t.rows)


def _csv(t: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", *t.header])
    for row in t.rows:
        w.writerow([t.name, *["" if c is None else c for c in row]])
    return buf.getvalue()


def render_one(t: Table, fmt: str = "md") -> str:
    return {"md": _md, "latex": _latex, "csv": _csv}[fmt](t)


def render(tables: Table | Sequence[Table], fmt: str = "md") -> str:
    if isinstance(tables, Table):
        tables = [tables]
    sep = "\n" if fmt == "csv" else "\n\n"
    return sep.join(render_one(t, fmt).rstrip("\n") for t in tables) + "\n"


EXT = {"md": "md", "latex": "tex", "csv": "csv"}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tea.report.tables", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dirs", nargs="+", type=Path, help="run folders (summary.json) or sweep folders")
    ap.add_argument("--paper", action="store_true", help="the paper's numbers beside ours")
    ap.add_argument("--format", choices=list(EXT), default="md")
    ap.add_argument("--table", action="append", choices=TABLES, help="tables to build (default: all that have rows)")
    ap.add_argument("--out", type=Path, help="also write one file per table into this folder")
    a = ap.parse_args(argv)
    errors: list[str] = []
    runs = load_runs(a.run_dirs, on_error=errors.append)
    for e in errors:
        print(f"skipped: {e}", file=sys.stderr)
    if not runs:
        print("no finished run folder among the arguments (each needs summary.json)", file=sys.stderr)
        return 2
    tables = build(runs, a.table or TABLES, a.paper)
    print(render(tables, a.format), end="")
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        for t in tables:
            (a.out / f"{t.name}.{EXT[a.format]}").write_text(render_one(t, a.format) + "\n", encoding="utf-8")
        print(f"wrote {len(tables)} tables to {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
