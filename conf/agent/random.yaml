_target_: tea.method.agent.RandomAgent
seed: ${seed}
