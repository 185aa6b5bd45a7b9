"""Opt-in (``callbacks=[default,case_study]``): at the end of a run, the case-study figure of its evidence
(``case_study.png``: frame, overlay, map with the zone, the decided and the final action of a few alarm steps),
as ``tea.report.case_study`` draws it. The run writes evidence with the ``evidence`` callback."""

from __future__ import annotations

import logging

from tea.callbacks.base import Callback
from tea.report.case_study import figure_title, find_cases, render

log = logging.getLogger("tea")


class CaseStudyFigure(Callback):
    def __init__(self, max_cases: int = 4, alarm_only: bool = True, file: str = "case_study.png"):
        self.max_cases, self.alarm_only, self.file = int(max_cases), bool(alarm_only), file

    def on_run_end(self, run) -> None:
        cases = find_cases(run.out, self.max_cases, alarm_only=self.alarm_only)
        if not cases:
            log.info("case study: no evidence step to show (evidence.save=tea keeps every TEA step)")
            return
        path = render(cases, run.out / self.file, title=figure_title(run.out, run.name))
        log.info("case study: %d cases -> %s", len(cases), path)
