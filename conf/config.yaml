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
  - callbacks: default  # progress bar, evidence, GT metrics, tracker, closed-loop figure (conf/callbacks/)
  - experiment: tea_agrivln
  - override hydra/job_logging: tea   # console only: run.log is opened by the runner once the run folder is locked
  - override hydra/help: tea
  - override hydra/hydra_logging: tea   # Hydra's lines without the sweep plugins' setup noise (tea.experiments.sweep)

# The run folder is results/<name>; rerunning the same name resumes it (finished episodes are skipped). The name
# carries the result-changing overrides of the command line: ...-superpixel,alarm.tau_plus=0.3 (tea.runtime.naming)
name: ${hydra:runtime.choices.experiment}-${hydra:runtime.choices.dataset}-${hydra:runtime.choices.vlm}-${hydra:runtime.choices.segmenter}${oc.select:sim.run_suffix.${mode},""}${tea_run_overrides:${hydra:overrides.task}}
out_dir: ${hydra:runtime.output_dir}
sweep_name: null      # folder of a multirun under results/sweeps/; null: named from the swept keys (tea.runtime.naming)
objective: SR         # what a run returns to a sweeper, larger is better: SR | NE (returns -NE) | ISR | SR_low | NE_high | ... (tea.experiments.sweep)
seed: 0
repeat: 1             # K > 1: the configuration K times, into <out_dir>/repeat-<k>/ (seed + k; tea.runtime.repeat)
mode: online          # online: stop querying once the A2A verdict is fixed | reference: the published horizon
                      # | closed_loop: the agent drives in the synthetic world (tea.sim, `sim:` below)
protocol: a2a         # a2a | a2a_v0 | a2a_v1 (see tea.score.protocol.PROTOCOLS)
workers: 1            # episodes in flight at once (threads; local models batch their calls across them)
shard: null           # "i/n": run only shard i of n of the selected episodes, into <out_dir>/shard-i-of-n/ (tea-merge joins them)
writer_threads: 2     # evidence images and GT metrics are written by these threads, off the step (0: inline)
resume: true          # skip finished episodes that re-derive (others run again); refuse another config's folder | strict: refuse an untrusted episode
progress: true
stop_grace_s: 3.0     # after Ctrl-C / SIGTERM: how long episodes being written may take before they are abandoned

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
decider:                  # tea's safer reply handling stays the default; experiment=tea_agrivln_released turns it off
  max_attempts: 3         # calls per decision: the first plus format reminders (released: 1, never re-asks)
  fallback_action: null   # action after the last failed repair; null is judged wrong, as in the published runs
  premature_stop: reask   # reask | allow: [STOP] while a subtask is not done (released: allow, the STOP counts)
  statement_tag: subtask_state  # subtask_state | state (released): the tag the prompt asks for and the parser reads
  action_parser: tea      # tea: tolerant tags, <think> dropped, "Forward" -> [FORWARD], two different actions unusable
                          # | released: the first <action> of the raw text, kept as written
  statement_rules: checked  # checked: pending -> doing -> done in order (SPEC) | released: any change whose "from"
                          # matches, only in the "NO.n changes from A to B" form
  failed_statement: drop  # drop | apply (released): the statement of a reply that stayed unusable (no action tag)
  message_layout: tagged  # tagged: [list + <current_image>, I, </current_image>] | released: [list, I] (+ map O)

loop:                     # the open-loop episode (tea.runtime.loop)
  horizon: released       # mode=reference runs to: released (the authors' loop: to the end of the integer second
                          # before label stop + 0.4 s; 9.08 s -> 9.8 s) | exact (label stop + 0.4 s; 9.08 s -> 9.4 s)
  states_logged_at: next_tick  # log.json: next_tick (released: an all-pending entry at 0, the states after tick t
                          # filed under t + 0.2, so ISR does not count the stop tick's own statement) | same_tick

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
  speculative_threads: 64  # threads the speculative classifications run on (same results)
  # Where the paper is silent, the authors' released TEA-AgriVLN code decides (docs/fidelity.md, one row each).
  filter_strict: false  # true: keep area > tau_a*h*w (released) | false: >= (the paper drops areas "< tau_a*h*w")
  filter_order: area    # numbering of kept masks: area (largest first, released) | segmenter (its own order)
  filter_iou: 0.9       # drop a mask whose IoU with a kept (larger) one is > this (released); null: keep duplicates
  frame_size: frame     # h x w of the area threshold and the zone: frame | camera (camera_size, released; equal on A2A)
  camera_size: [640, 360]  # (w, h) for frame_size=camera (the released config's camera)
  zone_raster: released # Z as pixels: released (row by row from the bottom, int() edges) | exact (pixel centres)
  round_to: 3           # S+ / S- rounded to this many decimals before the alarm's comparisons (released); null: exact
  border_px: 2          # outline of each overlay's mask (in c_u) and of each map mask (in c+ / c-): released 2; 0 none
  label: number         # overlay label: number (the paper: "its number i") | segment ("segment #i", released)
  tint: truncate        # colour blend: truncate (released: integer part) | round
  map_style: sequential # map O: sequential (mask by mask, G+ then G-, outlined: released) | union (G+ \ G-, then G-)
  classifier_message: tagged  # tagged: <robot_identity>, <images> text, "Segment i:" per O_i | released:
                        # "<robot_information> R </robot_information>", then I, O_1..O_m'
  classifier_tags: paper  # paper: <traversable_seg> / <non-traversable_seg> | released: <traversable_segments> /
                        # <non-traversable_segments>, items read by their trailing number ("segment #3" -> 3)

preflight:              # checked and loaded before the first episode (docs/fail_fast.md)
  enabled: true
  check_server: true    # GET <base_url>/models: the server is up, takes the key, serves the model
  timeout_s: 5.0

metrics:
  gt_robot: dog         # synthetic GT robot for traversability / alarm accuracy (dog | human | wheeled)

sim:                  # mode=closed_loop only (docs/closed_loop.md); ignored by the config hash of open-loop runs
  robot: dog            # traversability rules (tea.data.synth.gt) deciding what the robot collides with
  footprint:            # a dog-sized box around the camera: front / back of it, width (m)
    front: 0.15
    back: 0.55
    width: 0.35
  clearance_height: 0.6 # parts entirely above this height (canopies, roofs) do not block
  collision: block      # block: the move is refused, counted | end: the episode ends at the first collision
  time_limit_factor: 2.0   # the agent gets this x the label stop time
  success_distance: 2.0    # m: SR, oracle SR, early stops
  early_stop_lookahead: 0.5  # m of open ground ahead that makes a far-from-goal [STOP] an early stop
  spl_reference: gt_path   # gt_path: the labelled path length | euclidean: start-goal distance
  agent_jpeg: true      # frames JPEG round-tripped at the split's quality, as the agent sees A2A frames
  figure: true          # top-down map per episode (topdown.png)
  run_suffix:           # appended to the default run name per mode (closed-loop runs get their own folder)
    closed_loop: -closed_loop

evidence:
  save: alarm           # alarm | tea | none: which steps keep overlays, map, thoughts, S+ / S-
  max_per_episode: 50

hydra:
  output_subdir: null   # we save our own (redacted) config.yaml in the run folder
  run:
    dir: results/${name}
  sweep:               # -m runs: results/sweeps/<sweep_name or swept keys-hash>/<overrides>/, stable, so a rerun resumes
    dir: results/sweeps/${tea_sweep_dir:${sweep_name}}
    # Hydra's override_dirname without secret-looking keys (tea.core.secrets.override_dirname)
    subdir: ${tea_dirname:${hydra:overrides.task},${hydra:job.config.override_dirname.exclude_keys}}
  job:
    chdir: false
    config:
      override_dirname:
        # result-neutral keys and paths (a "/" would nest the folder) stay out of the job folder's name
        exclude_keys: [workers, progress, resume, sweep_name, shard, sweep, objective, tracker, cache.dir, dataset.root]
  callbacks:
    sweep_dir:          # multirun: its folder resolved once (swept keys + hash, or a timestamp) and pinned for every job
      _target_: tea.runtime.naming.PinSweepDir
    redact:             # scrubs keys from the multirun.yaml Hydra saves with the raw overrides
      _target_: tea.core.secrets.RedactHydraFiles
    sweep_summary:      # multirun: job.json per job; results/sweeps/<sweep_name>/sweep.{md,csv} + best.json
      _target_: tea.experiments.sweep.SweepSummary
    merge_shards:       # multirun end (runs before sweep_summary's): a job's shard-i-of-n folders, all n there, merged into it
      _target_: tea.runtime.merge.MergeShards
