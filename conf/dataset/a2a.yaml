# The real A2A benchmark: one folder per episode ({scene}_{n}/info.json, label.json, frames/).
root: ${oc.env:A2A_ROOT,data/A2A}
scenes: null     # e.g. [farm, village]
ids: null        # e.g. [farm_1, village_12]
limit: null
ground_file: null   # optional {episode_id: paved_road|dirt|meadow|sparse_plant}; default <root>/ground_categories.json
max_frame_pixels: 16000000   # a larger frame is a data error of its episode, read from its header, never decoded
strict: false   # true: A2A's own format only (episode_id, STOP to 999, the six scenes, 640x360); as tea-validate --strict
frame_size: [640, 360]   # [w, h] frames are resized to when read (what A2A and the released TEA code assume); null: as they are
