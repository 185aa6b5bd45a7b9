# TEA stage three's alarm rule (tea.method.alarm): never alarms (TEA's map and scores are still recorded).
_target_: tea.method.alarm.Never
