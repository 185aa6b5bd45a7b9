# No experiment tracker: the local results folder is the source of truth.
_target_: tea.callbacks.trackers.NullTracker
