"""The paper's numbers (SPEC section 6) and side-by-side tables of our runs against them.

The numbers are package data (paper_numbers.json), each an (SR, NE) pair on A2A: ``table1`` (method -> low (2
subtasks) / high (>= 3) / all), ``ablations`` (table 2: experiment -> all), and group -> experiment for ``subtasks``
(table 3: its w/o-TEA low row, 0.57, differs from table 1's 0.58 in the paper itself; each table keeps its own
numbers), ``ground`` (table 4) and ``scene`` (table 5).
"""

from __future__ import annotations

import argparse
import json

from tea.report import package_text

_NUMBERS = json.loads(package_text("paper_numbers.json"))
PAPER_TABLE1: dict[str, dict[str, list[float]]] = _NUMBERS["table1"]
PAPER_ABLATIONS: dict[str, list[float]] = _NUMBERS["ablations"]
PAPER_SUBTASKS: dict[str, dict[str, list[float]]] = _NUMBERS["subtasks"]
PAPER_GROUND: dict[str, dict[str, list[float]]] = _NUMBERS["ground"]
PAPER_SCENE: dict[str, dict[str, list[float]]] = _NUMBERS["scene"]
# which paper row an experiment config reproduces
EXPERIMENT_ROW = {"random": "Random", "fixed": "Fixed", "agrivln": "AgriVLN", "tea_agrivln": "TEA-AgriVLN"}

# the paper's method names in tables 3-5
PAPER_METHOD = {"tea_agrivln": "Ours", "agrivln": "w/o TEA"}
# table 2: which TEA stages each experiment keeps (segmentation, classification, alarm)
ABLATION_STAGES = {
    "tea_agrivln": (True, True, True),
    "tea_no_seg": (False, True, True),
    "tea_no_cls": (True, False, True),
    "agrivln": (False, False, False),
}


def paper_table1_md() -> str:
    """The paper's table 1 as markdown (what ``--paper`` compares against)."""
    head = "| method | " + " | ".join(f"{g} SR | {g} NE" for g in ("low", "high", "all")) + " |"
    lines = ["### Paper table 1 (A2A): low = 2 subtasks, high = >= 3", "", head, "|" + "---|" * 7]
    for name, row in PAPER_TABLE1.items():
        lines.append(f"| {name} | " + " | ".join(f"{row[g][0]:.2f} | {row[g][1]:.2f}" for g in ("low", "high", "all")) + " |")
    return "\n".join(lines)


def main(argv=None, prog: str = "python -m tea.report.paper") -> int:
    argparse.ArgumentParser(prog=prog, description="Print the paper's table 1 (our runs beside it: "
                            "tea-report tables RUN... --paper).").parse_args(argv)
    print(paper_table1_md())
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
