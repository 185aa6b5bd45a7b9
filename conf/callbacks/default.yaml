# The run's callbacks (tea.callbacks; hooks: tea.runtime.context). Add one: a class + a YAML file here, then
# callbacks=[default,NAME]; or on the command line +callbacks.NAME._target_=module.Class. Turn one off:
# callbacks.NAME=null. The older keys (progress, evidence.*, metrics.gt_robot, tracker=, sim.figure) still set them.
defaults:
  - progress
  - evidence
  - gt_metrics
  - tracker
  - topdown
  - segmenter_health
