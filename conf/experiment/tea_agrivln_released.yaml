# @package _global_
# TEA-AgriVLN as the authors' released code (github.com/AlexTraveling/TEA-AgriVLN) computes it, rule by rule:
# every option below is a row of docs/fidelity.md. Models and segmenter stay selectable (the released setting:
# llm=gpt41 vlm=gpt41mini segmenter=sam2, whose configs send what the released code sends).
agent:
  tea: true
tea:
  max_attempts: 1            # the classifier is asked once
  c_u: [203, 192, 255]       # config.yaml: overlay.color (the paper: 210, 210, 255)
  filter_strict: true        # area > threshold_rate x camera area
  filter_order: area
  filter_iou: 0.9
  frame_size: camera
  camera_size: [640, 360]
  zone_raster: released
  round_to: 3
  border_px: 2
  label: segment
  tint: truncate
  map_style: sequential
  classifier_message: released
  classifier_tags: released
decider:
  max_attempts: 1            # no format reminders
  premature_stop: allow
  statement_tag: state
  action_parser: released
  statement_rules: released
  failed_statement: apply
  message_layout: released
loop:
  horizon: released
  states_logged_at: next_tick
