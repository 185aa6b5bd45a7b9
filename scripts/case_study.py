"""Render a case-study figure (like the paper's) from the evidence of a run folder (tea.report.case_study).

    python scripts/case_study.py results/tea_agrivln-synthetic-heuristic-superpixel          # -> <run>/case_study.png
    python scripts/case_study.py results/tea_agrivln-synthetic-heuristic-superpixel --out docs/case_study.png
"""

from tea.report.case_study import main

if __name__ == "__main__":
    raise SystemExit(main())
