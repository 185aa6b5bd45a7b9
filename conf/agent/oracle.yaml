_target_: tea.method.agent.OracleAgent
