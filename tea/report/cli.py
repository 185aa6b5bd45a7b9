"""``tea-report SUBCOMMAND ...``: the report tools of a run (or sweep) folder as one command; ``COMMANDS`` lists the
subcommands with their one-line help (``tea-report --help``), ``tea-report SUBCOMMAND --help`` shows the options.
``python -m tea.report SUBCOMMAND ...`` is the same; each subcommand is also ``python -m tea.report.<module>``.
"""

from __future__ import annotations

import importlib
import sys
from typing import Callable, Sequence

# subcommand -> (module, one-line help); modules are imported only for the subcommand run
COMMANDS: dict[str, tuple[str, str]] = {
    "tables": ("tea.report.tables", "the paper's tables (1-5) from run / sweep folders, md | latex | csv"),
    "compare": ("tea.report.compare", "runs against a baseline on the same episodes: paired intervals, McNemar, Holm"),
    "power": ("tea.report.power", "episodes needed to detect an SR difference (paired and unpaired)"),
    "verify": ("tea.report.verify", "recompute a run's prompt hashes, split digest and every episode's score"),
    "html": ("tea.report.html", "the static episode browser -> RUN_DIR/report/index.html"),
    "figures": ("tea.report.figures", "SR / NE by scene and ground, alarm rates, sweep curves (PNG + PDF)"),
    "case-study": ("tea.report.case_study", "the paper-style case-study figure -> RUN_DIR/case_study.png"),
    "rerun": ("tea.report.rerun_view", "episodes as Rerun recordings -> RUN_DIR/rerun/<episode>.rrd ([viewer])"),
    "labels": ("tea.report.labels", "the label each run folder gets in tables and legends"),
    "label": ("tea.report.labelling", "a self-contained page to label one episode's frames -> label.json"),
    "episodes": ("tea.report.episodes", "one row per finished episode of a run folder (TSV)"),
    "paper": ("tea.report.paper", "the paper's table 1, as our tables compare against it"),
}


def _usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: tea-report {" + ",".join(COMMANDS) + "} ...", "", "subcommands:"]
    lines += [f"  {name.ljust(width)}  {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "tea-report SUBCOMMAND --help shows its options."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage(), file=sys.stdout if args else sys.stderr)
        return 0 if args else 2
    cmd, rest = args[0], args[1:]
    if cmd not in COMMANDS:
        print(f"tea-report: unknown subcommand {cmd!r} (one of: {', '.join(COMMANDS)})", file=sys.stderr)
        return 2

    module = importlib.import_module(COMMANDS[cmd][0])
    run: Callable[..., int] = module.main
    try:
        return int(run(rest, prog=f"tea-report {cmd}") or 0)
    except SystemExit as e:  # argparse's own exits (--help, a usage error) keep their status
        return e.code if isinstance(e.code, int) else 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
