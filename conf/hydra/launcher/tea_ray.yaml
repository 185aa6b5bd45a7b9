# Ray through hydra-ray-launcher (pip install -e ".[ray]"). Each multirun job becomes one Ray task with the
# resources below, on a running cluster (ray start --head ...; address: auto) or a local one (address: null):
#   python run.py -m hydra/launcher=tea_ray vlm=qwen segmenter=sam2 workers=16 shard=0/4,1/4,2/4,3/4
# then tea-merge the shard folders (docs/scaling.md). The run folders must be on storage every node sees.
defaults:
  - ray

ray:
  init:
    address: auto         # an existing cluster; null starts a local one
    # hydra-ray-launcher 1.2.2 sets object_store_memory (75 MB) unless the key is there, and Ray refuses it when
    # connecting to a running cluster (the cluster's `ray start --object-store-memory` decides); with address:
    # null, Ray's default size is used
    object_store_memory: null
  remote:
    num_gpus: 1
    num_cpus: 16
    max_calls: 1          # a fresh worker process per job: the model's GPU memory is freed between shards
