# The AgriVLN backbone; `tea: true` adds the TEA module (TEA-AgriVLN).
_target_: tea.method.agent.AgriVLNAgent
tea: true
