# Your own photos: COCO instance-segmentation JSON (polygons or RLE) + an image folder.
# An image's `episode_id` field (if any) groups frames for the train / held-out split.
source: coco
train:
  annotations: null         # data.train.annotations=/data/plants/instances.json
  images: null              # data.train.images=/data/plants/images
heldout:                    # optional separate held-out file; else a split of train by episode
  annotations: null
  images: null
categories: null            # category names to use (null: all)
ground: all
min_area_px: 64
heldout_fraction: 0.2
heldout_ids: null
split_seed: 0
views_per_frame: 2
augment:
  flip_p: 0.5
  scale: [0.8, 1.25]
  brightness: 0.2
  contrast: 0.2
  saturation: 0.2
  hue: 0.02
