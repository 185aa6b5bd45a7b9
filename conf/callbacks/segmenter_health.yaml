segmenter_health:     # a warning, once, when the segmenter keeps no segment on most TEA steps
  _target_: tea.callbacks.segmenter_health.SegmenterHealth
  _recursive_: false  # the segmenter's node is only named in the warning (and checked as the segmenter group)
  segmenter: ${segmenter}
  min_steps: 20
  max_empty_share: 0.5
