# TEA stage three's alarm rule (tea.method.alarm): the paper's rule: a decided [FORWARD] alarms iff S- > tau_-, a [STOP] iff S+ > tau_+ and S- < tau_-.
# Paper: tau_+ = 0.5, tau_- = 0.1. Your own rule: alarm._target_=mymodule.my_rule (docs/architecture.md).
_target_: tea.method.alarm.Bidirectional
tau_plus: 0.5
tau_minus: 0.1
