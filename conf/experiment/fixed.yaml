# @package _global_
# Baseline: fixed agent (no model is loaded).
defaults:
  - override /agent: fixed
# it loads no model and runs no segmenter: the run is named after what it really ran
name: ${hydra:runtime.choices.experiment}-${hydra:runtime.choices.dataset}${oc.select:sim.run_suffix.${mode},""}
