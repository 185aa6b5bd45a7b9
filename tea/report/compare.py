"""``tea-report compare BASELINE RUN... [--paper] [--format md|latex|csv]``: each run against the baseline on
the episodes both finished (paired by episode id): SR and NE differences with paired-bootstrap 95 % intervals, the
exact McNemar p on the discordant episodes, Holm-adjusted across the runs, the minimum detectable difference.
The same table as ``tea-report tables ... --baseline BASELINE --table paired`` (see tea.report.tables)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from tea.report.tables import EXT, RunFolderError, load_runs, paired, render


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.compare") -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    ap.add_argument("baseline", type=Path, help="the baseline run folder")
    ap.add_argument("run_dirs", nargs="+", type=Path, help="run folders or sweep folders to compare with it")
    ap.add_argument("--paper", action="store_true", help="a sig. column: yes only when the Holm-adjusted p < 0.05")
    ap.add_argument("--format", choices=list(EXT), default="md")
    a = ap.parse_args(argv)
    try:
        runs = load_runs([a.baseline, *a.run_dirs])
        print(render(paired(runs, runs[0], a.paper), a.format), end="")
    except RunFolderError as e:
        print(e, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
