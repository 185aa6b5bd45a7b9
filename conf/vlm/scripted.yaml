# Canned replies, for tests: vlm=scripted '+vlm.replies=[...]' (or fn: a dotted path to callable(messages) -> str).
# Calls beyond the list raise ScriptExhaustedError unless cycle is true.
_target_: tea.vlm.standins.scripted.ScriptedChatModel
replies: []
fn: null
cycle: false
name: scripted
