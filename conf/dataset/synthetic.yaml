# The synthetic A2A-format split, generated into the cache on first use (tea.data.synth).
root:
  _target_: tea.data.synth.ensure_synthetic
  cache_dir: ${cache.dir}/synthetic
  episodes_per_scene: 2 # without a preset (a preset has its own size)
  seed: 0
  preset: ${dataset.preset}
  workers: 0            # generator processes (first use only); 0 = every core
  progress: ${progress} # a progress bar while the split is generated
preset: null            # a2a: A2A's size and mix, 1,560 episodes (tea.data.synth.presets)
scenes: null
ids: null
limit: null
ground_file: null
max_frame_pixels: 16000000   # a larger frame is a data error of its episode, read from its header, never decoded
strict: false   # true: A2A's own format only (episode_id, STOP to 999, the six scenes, 640x360); as tea-validate --strict
frame_size: [640, 360]   # [w, h] frames are resized to when read (what A2A and the released TEA code assume); null: as they are
