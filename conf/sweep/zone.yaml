# @package _global_
# Optuna over the alarming zone's shape (paper: top base t_z 0.32, bottom base b_z 0.4, height h_z 0.1, as
# fractions of the image width / height).
#   python run.py -m +sweep=zone [hydra.sweeper.n_trials=30]
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

sweep_name: zone

hydra:
  sweeper:
    direction: maximize
    study_name: ${sweep_name}
    n_trials: 30
    n_jobs: 1
    max_failure_rate: 0.5
    sampler:
      seed: ${seed}
    params:
      tea.t_z: interval(0.1, 0.6)
      tea.b_z: interval(0.2, 0.9)
      tea.h_z: interval(0.05, 0.3)
