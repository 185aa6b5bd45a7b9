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
    python -m tea.report.tables results/* --paper        paper tables from run folders (md | latex | csv)
    python -m tea.report.html results/NAME               the episode browser -> results/NAME/report/index.html
    python run.py --cfg job                              print the composed config, run nothing
  Docs: README.md, docs/research.md.  Hydra's own flags: --hydra-help
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==
    experiment   the paper row to run: tea_agrivln (default) | agrivln | tea_no_seg | tea_no_cls | random | fixed | oracle
    dataset      synthetic (generated on first use) | a2a (dataset.root=...)
    vlm          the decision-maker's model: heuristic stand-in | scripted | qwen | vllm | gpt41mini | gpt41 | ollama_qwen
    llm          the planner's model (same = the vlm)
    classifier   TEA's classifier model (same = the vlm)
    segmenter    superpixel (CPU) | sam2 (the paper's) | zone (w/o segmentation)
    alarm        the alarm rule: bidirectional (paper) | forward_only | stop_only | never
    agent        agrivln | random | fixed | oracle (set by experiment)
    tracker      none | wandb (offline unless WANDB_MODE=online)
    sweep        with -m: +sweep=alarm_thresholds | tau_a | zone | robot_identity | ablations

  Options of each group:
  $APP_CONFIG_GROUPS

  Keys: seed, workers, mode (online | reference), protocol (a2a | a2a_v0 | a2a_v1), objective (SR | NE | ISR ...),
  name, resume, tea.* (paper hyperparameters), alarm.tau_plus / alarm.tau_minus, evidence.save, cache.dir.

  ${hydra.help.footer}
