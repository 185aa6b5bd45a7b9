# The synthetic generator's GT instances ({ep}/gt/instances), filtered by ground category and class,
# split into train / held-out by episode (never by frame).
source: synthetic
root:                       # the same split run.py's default dataset uses (shared cache)
  _target_: tea.data.synth.ensure_synthetic
  cache_dir: ${oc.env:TEA_CACHE,.cache/tea}/synthetic
  episodes_per_scene: 2
  seed: 0
  workers: 2
  scenes: null
root_dir: null              # an existing synthetic split folder (then root is not generated)
ground: sparse_plant        # paved_road | dirt | meadow | sparse_plant | a list | all
classes: null               # GT classes used as instances (null: every class but sky / ceiling / far_background)
exclude_classes: []
frame_stride: 10            # every 10th tick (2 s)
max_frames_per_episode: null
min_area_px: 64             # smaller GT instances are neither prompted nor scored
heldout_fraction: 0.34
heldout_ids: null           # or an explicit list of held-out episode ids
split_seed: 0
robot: dog                  # GT traversability for the zone upper bound
views_per_frame: 2          # cached encoder: augmented views per frame, each encoded once (view 0 = the frame)
augment:                    # aligned with the masks (torchvision v2); null disables
  flip_p: 0.5
  scale: [0.8, 1.25]
  brightness: 0.2
  contrast: 0.2
  saturation: 0.2
  hue: 0.02
