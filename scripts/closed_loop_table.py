"""Closed-loop runs side by side, with the open-loop A2A numbers of the same agents.

    python scripts/closed_loop_table.py results/*-closed_loop --open results/tea_agrivln-* results/agrivln-* ...

A closed-loop run ``X-closed_loop`` is paired with the open-loop run named ``X`` when it is given after --open.
Prints a markdown table (tea.sim.report.closed_vs_open_table).
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    from tea.sim.report import closed_vs_open_table

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("closed", nargs="+", help="closed-loop run folders")
    ap.add_argument("--open", nargs="*", default=[], help="open-loop run folders of the same agents")
    a = ap.parse_args(argv)
    closed = [d for d in a.closed if d not in a.open]
    try:
        print(closed_vs_open_table(closed, a.open))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
