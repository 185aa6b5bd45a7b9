"""The paper's numbers (SPEC section 6) and side-by-side tables of our runs against them."""

from __future__ import annotations

import argparse

# (SR, NE) on A2A: low (2 subtasks), high (>= 3), all
PAPER_TABLE1: dict[str, dict[str, tuple[float, float]]] = {
    "Random": {"low": (0.13, 7.30), "high": (0.04, 6.74), "all": (0.09, 7.03)},
    "Fixed": {"low": (0.00, 0.00), "high": (0.06, 6.32), "all": (0.03, 3.06)},
    "SIA-VLN": {"low": (0.52, 1.46), "high": (0.08, 5.12), "all": (0.31, 3.24)},
    "NavGPT": {"low": (0.51, 0.60), "high": (0.14, 5.01), "all": (0.33, 2.76)},
    "DILLM-VLN": {"low": (0.41, 1.36), "high": (0.32, 3.90), "all": (0.36, 2.60)},
    "AgriVLN": {"low": (0.58, 2.32), "high": (0.35, 3.54), "all": (0.47, 2.91)},
    "TEA-AgriVLN": {"low": (0.65, 2.09), "high": (0.43, 3.36), "all": (0.54, 2.70)},
    "Human": {"low": (0.93, 0.32), "high": (0.80, 0.82), "all": (0.87, 0.57)},
}
PAPER_ABLATIONS: dict[str, tuple[float, float]] = {
    "tea_agrivln": (0.54, 2.70),
    "tea_no_seg": (0.52, 2.75),
    "tea_no_cls": (0.51, 2.78),
    "agrivln": (0.47, 2.91),
}
# which paper row an experiment config reproduces
EXPERIMENT_ROW = {"random": "Random", "fixed": "Fixed", "agrivln": "AgriVLN", "tea_agrivln": "TEA-AgriVLN"}


# paper table 3 (task complexity): subtask group -> experiment -> (SR, NE). Its w/o-TEA low row (0.57) differs from
# table 1 (0.58) in the paper itself; each table keeps its own numbers.
PAPER_SUBTASKS: dict[str, dict[str, tuple[float, float]]] = {
    "low": {"tea_agrivln": (0.65, 2.09), "agrivln": (0.57, 2.32)},
    "high": {"tea_agrivln": (0.43, 3.36), "agrivln": (0.35, 3.54)},
}
# paper table 4 (ground categories) and table 5 (scene classes): group -> experiment -> (SR, NE)
PAPER_GROUND: dict[str, dict[str, tuple[float, float]]] = {
    "paved_road": {"tea_agrivln": (0.56, 3.13), "agrivln": (0.43, 3.34)},
    "dirt": {"tea_agrivln": (0.60, 2.27), "agrivln": (0.57, 2.33)},
    "meadow": {"tea_agrivln": (0.47, 2.33), "agrivln": (0.40, 2.76)},
    "sparse_plant": {"tea_agrivln": (0.55, 2.65), "agrivln": (0.55, 2.74)},
}
PAPER_SCENE: dict[str, dict[str, tuple[float, float]]] = {
    "farm": {"tea_agrivln": (0.71, 1.74), "agrivln": (0.66, 1.79)},
    "greenhouse": {"tea_agrivln": (0.49, 2.35), "agrivln": (0.35, 2.56)},
    "forest": {"tea_agrivln": (0.38, 3.31), "agrivln": (0.33, 3.68)},
    "mountain": {"tea_agrivln": (0.50, 2.85), "agrivln": (0.50, 2.84)},
    "garden": {"tea_agrivln": (0.56, 3.67), "agrivln": (0.49, 3.77)},
    "village": {"tea_agrivln": (0.80, 1.99), "agrivln": (0.47, 2.92)},
}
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
