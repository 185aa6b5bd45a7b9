case_study:           # opt-in: callbacks=[default,case_study] -> <run>/case_study.png at the end of the run
  _target_: tea.callbacks.case_study.CaseStudyFigure
  max_cases: 4
  alarm_only: true
