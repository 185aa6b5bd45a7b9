# Mirror runs to Weights & Biases (pip install -e ".[wandb]"). Offline unless you say otherwise:
# WANDB_MODE=online (key from WANDB_API_KEY) or tracker.mode=online. Files go to <run folder>/wandb/.
_target_: tea.callbacks.trackers.WandbTracker
project: tea-agrivln
entity: null
mode: ${oc.env:WANDB_MODE,offline}   # offline | online | disabled
group: null          # null: the sweep's name in a multirun, else the experiment
tags: []             # added to: experiment, dataset, segmenter, models, stand-in
dir: null            # null: the run folder
images: 4            # evidence cases logged (frame, overlay, map with zone)
table: true          # the per-episode wandb.Table
artifact: true       # summary.json, config.yaml, run.json as an artifact
init_timeout: 30     # seconds before an unreachable server gives up (the run goes on locally)
