gt_metrics:           # TEA vs synthetic ground truth per episode (tea_metrics.json); metrics.gt_robot picks the robot
  _target_: tea.callbacks.gt_metrics.GTTraversability
  robot: ${metrics.gt_robot}
