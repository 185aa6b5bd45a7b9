tracker:              # mirrors the run to the tracker chosen by the tracker= group (none | wandb)
  _target_: tea.callbacks.tracker.TrackerCallback
  tracker: ${tracker}
