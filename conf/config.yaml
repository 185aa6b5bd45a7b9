# TEA-AgriVLN. Compose with overrides, e.g.  python run.py segmenter=sam2 vlm=qwen  /  python run.py experiment=agrivln
defaults:
  - _self_            # first, so experiment overlays can override the values below
  - dataset: synthetic
  - vlm: heuristic
  - llm: same          # the planner's model; `same` = the VLM (one instance serves both)
  - classifier: same   # TEA's classifier model; `same` = the decision-maker's VLM
  - segmenter: superpixel
  - alarm: bidirectional
  - agent: agrivln
  - tracker: none
  - experiment: tea_agrivln

# The run folder is results/<name>; rerunning the same name resumes it (finished episodes are skipped).
name: ${hydra:runtime.choices.experiment}-${hydra:runtime.choices.dataset}-${hydra:runtime.choices.vlm}-${hydra:runtime.choices.segmenter}
out_dir: ${hydra:runtime.output_dir}
sweep_name: sweep     # folder of a multirun under results/sweeps/
seed: 0
mode: online          # online: stop querying once the A2A verdict is fixed | reference: the published horizon
protocol: a2a         # a2a | a2a_v0 | a2a_v1 (see tea.evaluate.PROTOCOLS)
workers: 1            # episodes in flight at once (threads; for API/vLLM backends)
writer_threads: 2     # evidence images and GT metrics are written by these threads, off the step (0: inline)
resume: true          # skip episodes whose evaluate.json exists; refuse a run folder made by another config
progress: true

cache:
  enabled: true
  dir: ${oc.env:TEA_CACHE,.cache/tea}   # shared across runs: model replies, segments, classifications

generation:            # the paper: temperature 1e-4
  temperature: 1.0e-4
  max_tokens: 1024
  top_p: null
  seed: null

planner:
  max_attempts: 3      # the first call plus format-reminder repairs
decider:
  max_attempts: 3
  fallback_action: null   # action after the last failed repair; null is judged wrong, as in the published runs
  premature_stop: reask   # reask | allow: [STOP] while a subtask is not done

tea:                    # paper hyperparameters (SPEC section 5); colours BGR
  tau_a: 0.02
  c_u: [210, 210, 255]
  c_plus: [185, 225, 255]
  c_minus: [210, 210, 255]
  alpha: 0.5
  robot_identity: This is a four-leg robotic dog.
  t_z: 0.32
  b_z: 0.4
  h_z: 0.1
  unlisted: unknown
  in_both: non_traversable
  draw_zone_in_map: false
  max_attempts: 2
  speculative: adaptive # classify while deciding: adaptive (unless the last decision rotated) | always | off; same results
  pool_workers: 0       # processes for CPU segmentation + overlay drawing/encoding for a remote classifier (0: in-process)

metrics:
  gt_robot: dog         # synthetic GT robot for traversability / alarm accuracy (dog | human | wheeled)

evidence:
  save: alarm           # alarm | tea | none: which steps keep overlays, map, thoughts, S+ / S-
  max_per_episode: 50

hydra:
  output_subdir: null   # we save our own (redacted) config.yaml in the run folder
  run:
    dir: results/${name}
  sweep:               # -m runs: results/sweeps/<sweep_name>/<overrides>/, stable, so a rerun resumes
    dir: results/sweeps/${sweep_name}
    subdir: ${hydra:job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [workers, progress, resume, sweep_name]
