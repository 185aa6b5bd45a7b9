# @package _global_
# Every robot identity R in the classifier input (paper: "This is a four-leg robotic dog."; the empty string is
# the "w/o classification" ablation). A grid: one trial each.
#   python run.py -m +sweep=robot_identity [metrics.gt_robot=wheeled]
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: grid

sweep_name: robot_identity

hydra:
  sweeper:
    direction: maximize
    study_name: ${sweep_name}
    n_trials: 4
    n_jobs: 1
    max_failure_rate: 0.5
    params:
      tea.robot_identity: choice('This is a four-leg robotic dog.', 'This is a wheeled robot.', 'This is a human.', '')
