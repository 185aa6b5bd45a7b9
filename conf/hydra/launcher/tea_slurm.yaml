# SLURM through hydra-submitit-launcher (pip install -e ".[slurm]"). One SLURM job per multirun job; shard a run
# over the jobs with shard=0/N,...,N-1/N and join the shard folders with tea-merge (docs/scaling.md):
#   python run.py -m hydra/launcher=tea_slurm hydra.launcher.partition=gpu vlm=qwen segmenter=sam2 workers=16 \
#       shard=0/4,1/4,2/4,3/4
# Any field of submitit_slurm can be overridden: hydra.launcher.timeout_min=600 hydra.launcher.account=...
defaults:
  - submitit_slurm

timeout_min: 720          # a 1,560-episode A2A shard with a 7B VLM and SAM2-L on one GPU takes hours
nodes: 1
tasks_per_node: 1         # one process per job: episodes run as threads (workers=) and batch on the GPU
gpus_per_node: 1
cpus_per_task: 16         # preprocessing, segmentation post-processing and JSON writing of workers= episodes
mem_gb: 64
array_parallelism: 64     # shards running at once
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
# Pre-emption and the time limit: SLURM's SIGTERM stops the run as Ctrl-C does (finished episodes kept, summary
# marked interrupted, exit 143); submitit's USR2 warning (signal_delay_s before the end) requeues the job, up to
# max_num_timeout times, and the requeued job resumes its run folder (finished episodes are skipped).
max_num_timeout: 3
signal_delay_s: 120
setup:                    # run on the node before python starts
  - export HF_HUB_OFFLINE=1
