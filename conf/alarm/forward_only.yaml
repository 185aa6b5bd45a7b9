# TEA stage three's alarm rule (tea.method.alarm): only a decided [FORWARD] alarms (S- > tau_-).
# Paper: tau_+ = 0.5, tau_- = 0.1. Your own rule: alarm._target_=mymodule.my_rule (docs/architecture.md).
_target_: tea.method.alarm.ForwardOnly
tau_plus: 0.5
tau_minus: 0.1
