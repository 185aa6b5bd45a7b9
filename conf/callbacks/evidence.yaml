evidence:             # overlays, map with zone, thoughts, S+ / S- of kept TEA steps (evidence.save / max_per_episode)
  _target_: tea.callbacks.evidence.EvidenceImages
  save: ${evidence.save}
  max_per_episode: ${evidence.max_per_episode}
