# Rule-based STAND-IN for planner, decision-maker and classifier: no weights, no network, deterministic.
# Results made with it are a stand-in's, not a model's. Rules: the docstring of tea/vlm/standins/heuristic.py.
# Thresholds are fractions of the image (x of the width, rows of the height, areas of the area).
_target_: tea.vlm.standins.heuristic.HeuristicVLM
name: heuristic:rules-v2
centre_tol: 0.12       # |target x - 0.5| under which it is straight ahead (turns end)
rotate_tol: 0.3        # offset beyond which a move subtask rotates toward its target
reach_area: 0.06       # target blob area share that counts as reached
reach_bottom: 0.93     # ... or its lowest row
see_area: 0.001        # smallest blob share that counts as visible
near_area: 0.03        # rethink: target near enough to finish when the way is blocked
near_bottom: 0.85
strict_bottom: 0.97    # rethink of a STOP on clear ground: lowest row that still confirms it
firm_factor: 1.5       # ... or area share, as a multiple of the reach area
open_frac: 0.6         # share of ground-looking pixels that makes the way ahead open
block_frac: 0.3        # rethink: non-traversable share of the alarming zone that blocks FORWARD
clear_frac: 0.5        # rethink: traversable share above which (with < clear_minus) a STOP is doubted
clear_minus: 0.1
colour_dist: 40.0      # Lab distance limit of a palette match
lightness_weight: 0.5  # weight of lightness in that distance (shading tolerance)
diff_thr: 12           # classifier: summed |O_i - I| marking a tinted pixel
label_box: [72, 48]    # classifier: number box (w, h px, full image) ignored when decoding masks
tall_frac: 0.25        # share of a region above the horizon that makes it tall (tree, crop, fence)
object_frac: 0.25      # share of landmark colours that makes a region an object
horizon: 0.4           # horizon row fraction when no sky is visible
c_plus: [185, 225, 255]  # the traversability map's tints (BGR): traversable ...
c_minus: [210, 210, 255] # ... and not
t_z: 0.32              # the alarming zone
b_z: 0.4
h_z: 0.1
analysis_width: 320    # images are shrunk to this width first (speed)
noise: 0.0             # > 0: perturbed answers, seeded by the conversation digest
