_target_: tea.method.agent.FixedAgent
action: "[FORWARD]"
