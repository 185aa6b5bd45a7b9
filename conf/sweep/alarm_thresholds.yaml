# @package _global_
# Optuna over the alarm thresholds (paper: tau_+ 0.5, tau_- 0.1).
#   python run.py -m +sweep=alarm_thresholds [hydra.sweeper.n_trials=40] [objective=NE] [hydra/launcher=joblib]
# Needs the [sweep] extra. Jobs: results/sweeps/alarm_thresholds/<overrides>/; table: sweep.md / sweep.csv.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

sweep_name: alarm_thresholds

hydra:
  sweeper:
    direction: maximize        # every objective is larger-is-better (NE returns -NE)
    study_name: ${sweep_name}
    n_trials: 20
    n_jobs: 1                  # trials asked per batch; with hydra/launcher=joblib raise it to run them in parallel
    max_failure_rate: 0.5      # a failed job is a failed trial; more than half of a batch failing stops the sweep
    sampler:
      seed: ${seed}
    params:
      alarm.tau_plus: interval(0.05, 0.95)
      alarm.tau_minus: interval(0.01, 0.5)
