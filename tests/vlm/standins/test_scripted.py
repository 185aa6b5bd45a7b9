import numpy as np
import pytest

from tea.vlm.base import ChatModel, ChatRequest, GenerationConfig, InfrastructureError, Message
from tea.vlm.standins.scripted import ScriptedChatModel, ScriptExhaustedError


def _msgs(text="hello world"):
    return [Message.text("system", "sys"), Message("user", [np.zeros((4, 4, 3), np.uint8), text])]


def test_replies_in_order_and_calls_recorded():
    m = ScriptedChatModel(["a", "b"])
    assert isinstance(m, ChatModel)
    g = GenerationConfig(max_tokens=5)
    assert m.chat(_msgs("one"), g).text == "a"
    assert m.chat(_msgs("two")).text == "b"
    assert len(m.calls) == 2
    assert m.calls[0].gen == g and m.calls[0].messages[1].texts == ["one"]
    assert m.calls[1].messages[1].images[0].shape == (4, 4, 3)
    assert m.remaining == 0


def test_runs_out_with_clear_error():
    m = ScriptedChatModel(["only"], name="planner-script")
    m.chat(_msgs())
    with pytest.raises(ScriptExhaustedError, match="planner-script.*ran out of replies"):
        m.chat(_msgs())
    empty = ScriptedChatModel()
    with pytest.raises(ScriptExhaustedError):
        empty.chat(_msgs())


def test_cycle_and_function_and_injected_errors():
    m = ScriptedChatModel(["x", "y"], cycle=True)
    assert [m.chat(_msgs()).text for _ in range(5)] == ["x", "y", "x", "y", "x"]

    f = ScriptedChatModel(fn=lambda msgs: msgs[-1].joined_text().upper())
    assert f.chat(_msgs("abc")).text == "ABC"
    assert f.remaining is None and len(f.calls) == 1

    e = ScriptedChatModel(["ok", InfrastructureError("boom")])
    assert e.chat(_msgs()).text == "ok"
    with pytest.raises(InfrastructureError):
        e.chat(_msgs())


def test_dotted_path_fn_and_batch():
    m = ScriptedChatModel(fn="os.path.basename")  # any importable callable(messages) -> str
    assert m.fn is not None
    b = ScriptedChatModel(["1", "2", "3"])
    out = b.chat_batch([ChatRequest(_msgs(str(i))) for i in range(3)])
    assert [r.text for r in out] == ["1", "2", "3"]
    assert out[0].completion_tokens == 1 and out[0].prompt_tokens > 0 and not out[0].cached
    with pytest.raises(ValueError):
        ScriptedChatModel(["a"], fn=lambda m: "b")
