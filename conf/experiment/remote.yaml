# @package _global_
# An agent served by tea-serve (docs/serving.md): every decision comes over the network from the server at
# agent.url, e.g.  python run.py mode=closed_loop experiment=remote agent.url=ws://HOST:8765/v1/policy
defaults:
  - override /agent: remote
# the models and the segmenter are the server's: this process loads none
name: ${hydra:runtime.choices.experiment}-${hydra:runtime.choices.dataset}${oc.select:sim.run_suffix.${mode},""}
