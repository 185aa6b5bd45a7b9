# The CPU fallback learns too: Optuna search over the superpixel segmenter's thresholds against the same GT.
kind: superpixel
base_config: conf/segmenter/superpixel.yaml   # the config to start from (its values are the first trial)
n_trials: 30
timeout_s: null
objective: miou             # miou | recall | zone_accuracy (on the training episodes)
space:                      # argument: [float|int, low, high(, log)] or [categorical, a, b, ...]
  merge_threshold: [float, 4.0, 30.0]
  texture_weight: [float, 0.0, 2.0]
  region_size: [int, 8, 24]
  min_region_frac: [float, 0.001, 0.02, log]
