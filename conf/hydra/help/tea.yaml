# `python run.py --help` / `tea-run --help`: the app's own help (Hydra's is `--hydra-help`).
app_name: tea
header: |
  tea: TEA-AgriVLN on the A2A benchmark (agricultural vision-and-language navigation).
  python run.py [group=option ...] [key=value ...]     (tea-run is the same app)
footer: |
  Common commands:
    python run.py                                        the default job: TEA-AgriVLN, synthetic split, heuristic stand-in
    python run.py experiment=agrivln                     a paper row (agrivln, tea_no_seg, tea_no_cls, random, fixed, oracle)
    python run.py segmenter=sam2 vlm=qwen                the real models (weights under checkpoints/)
    python run.py dataset=a2a dataset.root=/data/A2A     the real benchmark
    python run.py -m +sweep=ablations                    the ablation table as one multirun
    python run.py -m +sweep=alarm_thresholds hydra.sweeper.n_trials=20    Optuna over tau_+ / tau_- ([sweep] extra)
    tea-report tables results/* --paper                  paper tables from run folders (md | latex | csv)
    tea-report html results/NAME                         the episode browser -> results/NAME/report/index.html
    python run.py dataset.limit=2                        a quick look at the first two episodes
    python run.py shard=0/4 ; tea-merge results/NAME results/NAME/shard-*     a run split over machines
    python run.py mode=closed_loop                       the agent drives in the synthetic world
    tea-finetune preset=smoke name=smoke                 fine-tune the segmenter (its own app: tea-finetune --help)
    python run.py --cfg job                              print the composed config, run nothing
  Docs: README.md, docs/research.md.  Hydra's own flags: --hydra-help
# the groups are listed by hand, not with Hydra's $APP_CONFIG_GROUPS: that would also list the fine-tuning app's
# groups (conf/finetune/*, see `tea-finetune --help`); tests/test_wheel.py checks every option file is named here
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==
    experiment   the paper row to run: tea_agrivln (default) | tea_agrivln_released | agrivln | tea_no_seg | tea_no_cls | random | fixed | oracle | remote
    dataset      synthetic (generated on first use) | a2a (dataset.root=...)
    vlm          the decision-maker's model: heuristic stand-in | scripted | qwen | vllm | gpt41mini | gpt41 | ollama_qwen | ollama_qwen3vl
    llm          the planner's model: same (the vlm, default) | gpt41 | ollama_deepseek
    classifier   TEA's classifier model: same (the vlm, default) | heuristic | qwen | vllm | gpt41mini | gpt41 | ollama_qwen | ollama_qwen3vl
    segmenter    superpixel (CPU) | sam2 (the paper's) | zone (w/o segmentation)
    alarm        the alarm rule: bidirectional (paper) | forward_only | stop_only | never | alarm._target_=mod.fn
    agent        agrivln | random | fixed | oracle | remote (set by experiment)
    tracker      none | wandb (offline unless WANDB_MODE=online)
    callbacks    default | none | [default,case_study] (each: progress evidence gt_metrics tracker topdown segmenter_health)
                 one more: +callbacks.NAME._target_=module.Class;  one off: callbacks.NAME=null
    sweep        with -m: +sweep=alarm_thresholds | tau_a | zone | robot_identity | ablations

  == Keys (key=value) ==
    mode               online (default: stop querying once the verdict is fixed) | reference (the published horizon)
                       | closed_loop (the agent drives in the synthetic world; docs/closed_loop.md)
    dataset.limit      the first N episodes only; dataset.ids=[farm_1,...] / dataset.scenes=[farm,...] select by name
                       (a subset run resuming a fuller folder: its figures go to summary-<selection>.json)
    shard=i/n          shard i of n of the selected episodes, into <out_dir>/shard-i-of-n/ (tea-merge joins them)
    workers            episodes in flight at once;  resume (true: skip finished episodes);  name (the run folder)
    protocol           a2a | a2a_v0 | a2a_v1;  objective (SR | NE | ISR ..., what a sweep optimises);  seed
    tea.*              paper hyperparameters (tau_a, t_z, b_z, h_z, robot_identity ...);  alarm.tau_plus / alarm.tau_minus
    evidence.save      alarm | tea | none;  cache.dir;  progress;  sim.* (closed loop)

  ${hydra.help.footer}
