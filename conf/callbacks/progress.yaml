progress:             # the episode bar with the running SR / NE (progress=false: off)
  _target_: tea.callbacks.progress.ProgressBar
  enabled: ${progress}
