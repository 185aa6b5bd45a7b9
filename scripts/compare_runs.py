"""Print runs side by side with the paper's numbers: a thin wrapper of ``python -m tea.report.tables --paper``.

    python scripts/compare_runs.py results/tea_agrivln-* results/agrivln-* results/sweeps/ablations [--format latex]
"""

import sys

from tea.report.tables import main

if __name__ == "__main__":
    args = sys.argv[1:]
    raise SystemExit(main(args if "--paper" in args else ["--paper", *args]))
