topdown:              # mode=closed_loop: topdown.png per episode (sim.figure=false: off)
  _target_: tea.callbacks.topdown.TopDownFigure
  enabled: ${sim.figure}
