tracker:              # mirrors the run to the tracker chosen by the tracker= group (none | wandb)
  _target_: tea.callbacks.tracker.TrackerCallback
  _recursive_: false  # the callback builds the tracker itself (its node is checked as the tracker group)
  tracker: ${tracker}
