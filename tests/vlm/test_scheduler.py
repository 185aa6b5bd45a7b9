"""ScheduledChatModel: chat() calls of many episodes become batched chat_batch calls of the backend."""

import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from tea.vlm.base import BaseChatModel, ChatReply, GenerationConfig, InfrastructureError, Message
from tea.vlm.registry import build_models
from tea.vlm.scheduler import ScheduledChatModel, wants_batching


class EchoBatchModel(BaseChatModel):
    """Answers each request with its own text and records every chat_batch call."""

    name = "echo:test"
    batch_size = 4
    max_wait_ms = 20.0
    dynamic_batching = True

    def __init__(self, fail_on=None):
        self.calls = []
        self.fail_on = fail_on
        self.lock = threading.Lock()

    def chat(self, messages, gen=None):
        raise AssertionError("a scheduled model is called in batches")

    def chat_batch(self, requests):
        with self.lock:
            self.calls.append([(r.messages[-1].joined_text(), r.gen) for r in requests])
        texts = [r.messages[-1].joined_text() for r in requests]
        if self.fail_on is not None and self.fail_on in texts:
            raise InfrastructureError("server down")
        return [ChatReply(text=f"echo {t}", model="echo") for t in texts]


def _ask(model, text, gen=None):
    return model.chat([Message.text("user", text)], gen).text


def test_concurrent_roles_share_batches_grouped_by_settings():
    inner = EchoBatchModel()
    m = ScheduledChatModel(inner, expected=lambda: 8)
    greedy, other = GenerationConfig(max_tokens=8), GenerationConfig(max_tokens=9)
    jobs = [(f"id{i}", greedy if i % 2 else other) for i in range(16)]
    with ThreadPoolExecutor(8) as pool:
        replies = list(pool.map(lambda j: _ask(m, *j), jobs))
    assert replies == [f"echo {t}" for t, _ in jobs]
    assert sorted(t for c in inner.calls for t, _ in c) == sorted(t for t, _ in jobs)
    assert all(len(c) <= 4 and len({g for _, g in c}) == 1 for c in inner.calls)
    assert len(inner.calls) < len(jobs)  # batching happened
    assert m.name == inner.name and m.batch_size == 4  # attributes reach the backend
    m.close()


def test_batch_errors_reach_every_caller_of_that_batch():
    inner = EchoBatchModel(fail_on="bad")
    m = ScheduledChatModel(inner, max_wait_ms=200, expected=lambda: 3)
    with ThreadPoolExecutor(3) as pool:
        futs = [pool.submit(_ask, m, t) for t in ("ok1", "bad", "ok2")]
        outcomes = []
        for f in futs:
            try:
                outcomes.append(f.result(timeout=10))
            except InfrastructureError as e:
                outcomes.append(type(e).__name__)
    assert len(inner.calls) == 1 and outcomes == ["InfrastructureError"] * 3  # all three were one batch
    assert _ask(m, "ok3") == "echo ok3"  # the next batch works
    m.close()


def test_registry_batching_switch(tmp_path):
    scripted = {"_target_": "tea.vlm.standins.scripted.ScriptedChatModel", "replies": ["a", "b"], "name": "scripted:t"}
    models = build_models({"decider": {**scripted, "batching": True}, "planner": dict(scripted)})
    assert isinstance(models["decider"], ScheduledChatModel)
    assert models["decider"].inner is models["planner"]  # one backend instance
    assert not wants_batching(models["planner"])  # scripted models do not ask for it
    assert _ask(models["decider"], "q") == "a"
    with pytest.raises(Exception):
        build_models({"decider": {**scripted, "batching": True, "_target_": "no.such.Target"}})
