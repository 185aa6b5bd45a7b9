# @package _global_
# Optuna over the area filter tau_a (paper: 0.02; masks smaller than tau_a * h * w are dropped).
#   python run.py -m +sweep=tau_a [hydra.sweeper.n_trials=20]
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

sweep_name: tau_a

hydra:
  sweeper:
    direction: maximize
    study_name: ${sweep_name}
    n_trials: 12
    n_jobs: 1
    max_failure_rate: 0.5
    sampler:
      seed: ${seed}
    params:
      tea.tau_a: tag(log, interval(0.002, 0.2))
