# The synthetic A2A-format split, generated into the cache on first use (tea.data.synth).
root:
  _target_: tea.data.synth.ensure_synthetic
  cache_dir: ${cache.dir}/synthetic
  episodes_per_scene: 2
  seed: 0
  workers: 2            # generator processes (first use only)
  progress: ${progress} # a progress bar while the split is generated
scenes: null
ids: null
limit: null
ground_file: null
max_frame_pixels: 16000000   # a larger frame is a data error of its episode, read from its header, never decoded
