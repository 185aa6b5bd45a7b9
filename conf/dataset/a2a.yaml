# The real A2A benchmark: one folder per episode ({scene}_{n}/info.json, label.json, frames/).
root: ${oc.env:A2A_ROOT,data/A2A}
scenes: null     # e.g. [farm, village]
ids: null        # e.g. [farm_1, village_12]
limit: null
ground_file: null   # optional {episode_id: paved_road|dirt|meadow|sparse_plant}; default <root>/ground_categories.json
max_frame_pixels: 16000000   # a larger frame is a data error of its episode, read from its header, never decoded
