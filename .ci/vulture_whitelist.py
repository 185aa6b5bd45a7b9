"""Names ``vulture tea --min-confidence 60`` reports that are used, each group with the reason (.ci/run runs it
with this file, so a new finding fails CI until it is deleted or listed here). Parsed by vulture, never imported."""

# Hooks called by name: tea.callbacks.base.Callbacks.call (run / episode / step) and Hydra's Callback protocol
on_run_start, on_episode_start, on_episode_end, on_run_end
on_multirun_start, on_multirun_end, on_job_start, on_job_end, on_compose_config

# Classes named only by a config's _target_ (conf/**/*.yaml) or a hydra.callbacks entry
CaseStudyFigure, EvidenceImages, GTTraversability, ProgressBar, SegmenterHealth, TopDownFigure, TrackerCallback
WandbTracker, RandomAgent, FixedAgent, ZoneSegmenter, HeuristicVLM, ScriptedChatModel
RedactHydraFiles, SweepSummary, PluginNoiseFilter, PinSweepDir, MergeShards
ForwardOnly, StopOnly, Never  # the alarm rules of conf/alarm/*.yaml

# Protocols of the standard library and of other libraries: called by them, not by us
writelines  # io.TextIOBase, on the redacting stream (tea.core.secrets)
exc_text  # logging.LogRecord's cached traceback text, cleared so a redacted one is formatted
writeable  # numpy's array flag (arr.flags.writeable = False: frames are read-only)
padding_side, pad_token  # the HF tokenizer's settings for left-padded batches (tea.vlm.hf)
max_new_tokens, top_k  # the HF GenerationConfig's fields, set on it (tea.vlm.hf)
pre_tokenizer, decoder  # the tokenizers library's pipeline of the tiny random Qwen (tea.vlm.standins.tiny)
__getattr__  # PEP 562 lazy module attributes (tea.vlm, tea.data.synth)

# Record fields read by name (JSON files, tables, the error line) or through dataclasses.asdict
description  # a preset's and a protocol's description field (the protocol's to_json: dataclasses.asdict)
stop_tick, window_right, window_size  # the stop decision's fields (dataclass fields read by the tests and asdict)
subtask, start_condition, end_condition  # tea.core.types.Subtask's fields (its to_dict: dataclasses.asdict)
remaining  # the scripted stand-in's replies left (tests and the fail-fast docs read it)
_share  # set in __init__ / __setstate__, read by the share property (__dict__.get)
# tea.core.records: fields written by to_json (dataclasses.fields) into summary.json and the tables' rows
ISR_done, ISR_total, alarms, tea_steps, rethinks, flips, model_calls, agent_steps, scope, folder_episodes

# Declarations of config keys read from the config by name, never as attributes (tea.runtime.settings: the schema and
# the neutral keys are made from these fields)
gt_robot, check_server, states_logged_at, writer_threads, stop_grace_s, run_suffix
figure  # sim.figure: read by conf/callbacks/topdown.yaml (${sim.figure})

# Public API used by tests, scripts and docs (kept on purpose)
load_frame  # Episode.load_frame(i): the documented way to read a frame (docs/fail_fast.md, docs/closed_loop.md)
RemoteAgent  # tea.serve.client: the policy server's client, what a user imports (docs)
pids  # WorkerPool.pids(): the live worker processes (what a supervisor or a test kills)
decode_frame  # tea.core.frames: decode a frame file strictly (docs/fail_fast.md; the run decodes bytes read once)
validate_episode  # tea.data.validate's per-episode check (tea-validate checks a folder of them)
zone_mask_rows  # the released code's rasterisation of the zone, chosen by raster="released" (docs/fidelity.md)
MODEL_ID, save_tiny_random_qwen  # the tiny random Qwen the hf tests and scripts/bench_hf.py build
reset_gates  # forget every server's gate: tests and scripts/bench.py (a fresh server on a reused port)
closed_vs_open_table  # tea.sim.report: scripts/closed_loop_table.py, docs/closed_loop.md
