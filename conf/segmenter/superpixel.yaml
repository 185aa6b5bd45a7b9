# CPU default: OpenCV-contrib superpixels merged into instance-like regions (disjoint masks covering the frame).
_target_: tea.segment.superpixel.SuperpixelSegmenter
algorithm: slic          # slic | slico | mslic | seeds
region_size: 12          # SLIC superpixel side (px at the working scale: 24 px in the frame)
ruler: 10.0              # SLIC compactness (ignored by SLICO, which adapts it)
iterations: 4            # SLIC / SEEDS iterations
num_superpixels: 400     # SEEDS only
seeds_levels: 4          # SEEDS block levels
seeds_prior: 2           # SEEDS smoothing prior
seeds_histogram_bins: 5  # SEEDS colour histogram bins
min_element_size: 25     # SLIC connectivity enforcement, % of region_size (0: off)
scale: 0.5               # working scale of the superpixel step (1.0 with region_size 24: ~3x slower, no more accurate)
blur: 3                  # Gaussian blur kernel before superpixels (0 or 1: none; even values bumped to odd)
merge_threshold: 12.0    # merge adjacent regions while Lab distance + texture term < this
texture_weight: 0.5      # weight of the texture (mean Sobel of L) difference in that distance
min_region_frac: 0.005   # smaller regions join their most similar neighbour
max_regions: null        # null: no cap on the region count
