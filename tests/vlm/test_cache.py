import json
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from tea.core.cache import DB_NAME, Store
from tea.vlm.base import ChatRequest, GenerationConfig, Message
from tea.vlm.cache import CachedChatModel
from tea.vlm.standins.scripted import ScriptedChatModel
from tests.core.test_cache import _names


def _msgs(text="go", value=0):
    img = np.full((8, 8, 3), value, np.uint8)
    return [Message.text("system", "You are a robot."), Message("user", [img, text])]


def _counter():
    n = {"i": 0}

    def fn(messages):
        n["i"] += 1
        return f"reply-{n['i']}:{messages[-1].texts[-1]}"

    return ScriptedChatModel(fn=fn, name="scripted:counter")


def test_hit_returns_cached_reply(tmp_path):
    inner = _counter()
    m = CachedChatModel(inner, tmp_path)
    assert m.name == inner.name
    a = m.chat(_msgs())
    b = m.chat(_msgs())
    assert not a.cached and b.cached
    assert a.text == b.text and b.prompt_tokens == a.prompt_tokens
    assert len(inner.calls) == 1
    assert m.stats["hits"] == 1 and m.stats["misses"] == 1 and m.stats["writes"] == 1
    # One SQLite database in the folder, the reply a JSON record in it named by its key.
    assert {p.name for p in tmp_path.iterdir()} <= {DB_NAME, DB_NAME + "-wal", DB_NAME + "-shm"}
    assert _names(m.store) == [m.key(_msgs(), GenerationConfig()) + ".json"]
    # Shared across runs: a fresh wrapper over the same folder hits, and so does another process's store.
    again = CachedChatModel(_counter(), tmp_path).chat(_msgs())
    assert again.cached and again.text == a.text
    other = CachedChatModel(_counter(), tmp_path)
    other._store = Store(tmp_path)  # what a second process opens
    assert other.chat(_msgs()).text == a.text and not other.inner.calls


def test_key_covers_images_text_model_and_settings(tmp_path):
    inner = _counter()
    m = CachedChatModel(inner, tmp_path)
    m.chat(_msgs())
    m.chat(_msgs(value=1))  # one pixel value differs
    m.chat(_msgs(text="stop"))
    m.chat(_msgs(), GenerationConfig(max_tokens=7))
    assert len(inner.calls) == 4
    other = ScriptedChatModel(fn=lambda msgs: "other", name="scripted:other")
    assert CachedChatModel(other, tmp_path).chat(_msgs()).text == "other"  # another model: its own entries


def test_nondeterministic_settings_bypass(tmp_path):
    inner = _counter()
    m = CachedChatModel(inner, tmp_path)
    hot = GenerationConfig(temperature=0.8)
    r1, r2 = m.chat(_msgs(), hot), m.chat(_msgs(), hot)
    assert r1.text != r2.text and not r2.cached and m.stats["bypassed"] == 2
    assert not list(tmp_path.iterdir())
    seeded = GenerationConfig(temperature=0.8, seed=3)  # a seed makes it deterministic
    assert m.chat(_msgs(), seeded).text == m.chat(_msgs(), seeded).text
    off = CachedChatModel(_counter(), tmp_path / "off", enabled=False)
    off.chat(_msgs())
    off.chat(_msgs())
    assert len(off.inner.calls) == 2 and not (tmp_path / "off").exists()


@pytest.mark.parametrize("garbage", [b"", b"{not json", b'{"key": "wrong", "text": "x"}', b"[1, 2]", b"\xff\xfe"])
def test_corrupt_record_is_a_miss_and_is_superseded(tmp_path, garbage):
    inner = _counter()
    m = CachedChatModel(inner, tmp_path)
    key = m.key(_msgs(), GenerationConfig())
    m.store.put(f"{key}.json", garbage)  # a whole record (CRC fine) whose content is not a reply for this key
    r = m.chat(_msgs())
    assert not r.cached and len(inner.calls) == 1 and m.stats["corrupt"] == 1
    assert json.loads(m.store.get(f"{key}.json"))["key"] == key
    assert m.chat(_msgs()).cached


def test_damaged_bytes_on_disk_are_a_miss(tmp_path):
    inner = _counter()
    m = CachedChatModel(inner, tmp_path)
    m.chat(_msgs())
    m.store.close()
    db = tmp_path / DB_NAME
    raw = bytearray(db.read_bytes())
    raw[raw.index(b"reply-1:go")] ^= 0xFF  # flip a byte of the stored reply: its CRC no longer matches
    db.write_bytes(bytes(raw))
    fresh = CachedChatModel(inner, tmp_path)
    fresh._store = Store(tmp_path)
    assert not fresh.chat(_msgs()).cached and fresh.stats["corrupt"] == 1 and len(inner.calls) == 2


def test_previous_layouts_are_not_read(tmp_path):
    inner = _counter()
    m = CachedChatModel(inner, tmp_path / "a")
    m.chat(_msgs())
    key = m.key(_msgs(), GenerationConfig())
    p = tmp_path / "old" / key[:2] / f"{key}.json"  # a file per reply, as before format 2
    p.parent.mkdir(parents=True)
    p.write_bytes(m.store.get(f"{key}.json"))
    old = CachedChatModel(_counter(), tmp_path / "old")
    assert not old.chat(_msgs()).cached and old.chat(_msgs()).cached  # a cache: misses once


def test_batch_sends_only_misses_and_dedupes(tmp_path):
    inner = _counter()
    m = CachedChatModel(inner, tmp_path)
    m.chat(_msgs("a"))
    reqs = [ChatRequest(_msgs(t)) for t in ("a", "b", "c", "b")]
    out = m.chat_batch(reqs)
    assert [r.cached for r in out] == [True, False, False, False]
    assert out[1].text == out[3].text
    sent = [c.messages[-1].texts[-1] for c in inner.calls]
    assert sent == ["a", "b", "c"]  # "a" was a hit, the second "b" rode along with the first
    assert all(r.cached for r in m.chat_batch(reqs))


def test_concurrent_writers_leave_valid_files(tmp_path):
    errors = []

    def work(seed):
        try:
            m = CachedChatModel(ScriptedChatModel(fn=lambda msgs: "same", name="scripted:same"), tmp_path)
            for i in range(20):
                assert m.chat(_msgs(str(i % 5))).text == "same"
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(s,)) for s in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    store = Store(tmp_path)  # a fresh reader sees five whole records
    names = _names(store)
    assert len(names) == 5 and all(json.loads(store.get(n))["text"] == "same" for n in names)
    store.close()


def test_unwritable_cache_does_not_break_calls(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")  # cache_dir below a regular file: mkdir fails
    m = CachedChatModel(_counter(), blocker / "cache")
    assert m.chat(_msgs()).text.startswith("reply-1")
    assert m.stats["writes"] == 0


def test_delegates_attributes(tmp_path):
    inner = _counter()
    m = CachedChatModel(inner, tmp_path)
    m.chat(_msgs())
    assert m.calls is inner.calls  # attributes the wrapper lacks come from the inner model
    assert os.fspath(m.cache_dir) == os.fspath(tmp_path)


# --------------------------------------------------------------------------- issue 9, case 8: no stale answers


def _key(model, tmp_path):
    from tea.vlm.base import GenerationConfig, Message
    from tea.vlm.cache import CachedChatModel

    img = np.zeros((4, 4, 3), dtype=np.uint8)
    return CachedChatModel(model, tmp_path).key([Message("user", ["hi", img])], GenerationConfig())


def test_key_covers_what_changes_model_input_or_output(tmp_path):
    from tea.vlm.hf import HFChatModel
    from tea.vlm.openai_backend import OpenAIChatModel

    hf = dict(model="Qwen/Qwen2.5-VL-7B-Instruct", checkpoints_dir=None, max_pixels=401408)
    base = _key(HFChatModel(**hf), tmp_path)
    for change in ({"max_pixels": 200704}, {"min_pixels": 3136}, {"dtype": "float32"},
                   {"attn_implementation": "eager"}, {"revision": "abc123"}, {"model": "Qwen/Qwen2.5-VL-3B-Instruct",
                                                                             "name": "hf:Qwen/Qwen2.5-VL-7B-Instruct"}):
        assert _key(HFChatModel(**{**hf, **change}), tmp_path) != base, change
    assert _key(HFChatModel(**hf, batch_size=1, device_map="cpu"), tmp_path) == base  # batching and placement

    api = dict(model="gpt-4.1-mini", api_key_env="OPENAI_API_KEY")
    base = _key(OpenAIChatModel(**api), tmp_path)
    for change in ({"image_format": "jpeg"}, {"image_detail": "low"}, {"extra_body": {"top_k": 5}},
                   {"model": "gpt-4.1", "name": "openai:gpt-4.1-mini"}):
        assert _key(OpenAIChatModel(**{**api, **change}), tmp_path) != base, change
    jpeg = _key(OpenAIChatModel(**api, image_format="jpeg"), tmp_path)
    assert _key(OpenAIChatModel(**api, image_format="jpeg", jpeg_quality=70), tmp_path) != jpeg
    # transport only, and secrets: the same answers
    for same in ({"timeout_s": 5}, {"max_retries": 0}, {"backoff_s": 9.0}, {"base_url": "http://other:8000/v1"},
                 {"batch_concurrency": 1}, {"jpeg_quality": 70}, {"extra_body": {"api_key": "sk-rotated-123456"}}):
        assert _key(OpenAIChatModel(**{**api, **same}), tmp_path) == base, same


def _hand_list_identity(m, model=None):
    """The OpenAI backend's cache identity as its hand list wrote it, before the key was read from the annotations."""
    from tea.core.secrets import is_secret_key

    return json.dumps({
        "model": model or m.model, "image_format": m.image_format,
        "jpeg_quality": m.jpeg_quality if m.image_format == "jpeg" else None,
        "original_bytes": m.original_bytes, "image_detail": m.image_detail,
        "max_tokens_field": m.max_tokens_field,
        "extra_body": {k: v for k, v in (m.extra_body or {}).items() if not is_secret_key(k)},
        **({"sampling": list(m.sampling)} if m.sampling is not None else {}),
        **({"source_bytes": True} if m.source_bytes else {}),
    }, sort_keys=True, default=str)


def test_the_key_read_from_the_annotations_is_the_hand_lists_for_every_shipped_config():
    """Users' reply caches stay valid: for every shipped OpenAI-compatible config (and variants of each), the key
    derived from the constructor's annotations is byte for byte the one the hand list made."""
    import hydra.utils
    from omegaconf import OmegaConf

    from tea.vlm.openai_backend import OpenAIChatModel

    root = Path(__file__).resolve().parents[2] / "conf"
    shipped = [p for g in ("vlm", "classifier", "llm") for p in sorted((root / g).glob("*.yaml"))
               if "openai_backend.OpenAIChatModel" in p.read_text()]
    assert len(shipped) >= 6
    variants = ({}, {"image_format": "jpeg", "jpeg_quality": 70}, {"image_format": "jpg"}, {"sampling": []},
                {"sampling": ["temperature", "seed"]}, {"source_bytes": True}, {"source_bytes": False},
                {"extra_body": {"top_k": 5, "api_key": "sk-x"}}, {"finish_reasons": ["stop", "length"]},
                {"image_detail": "low", "original_bytes": False, "max_tokens_field": "max_completion_tokens"})
    for path in shipped:
        node = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
        for change in variants:
            m = hydra.utils.instantiate({**node, **change})
            assert isinstance(m, OpenAIChatModel)
            assert m.cache_identity() == _hand_list_identity(m), (path.name, change)
            assert m.cache_identity("other-model") == _hand_list_identity(m, "other-model"), (path.name, change)


def test_heuristic_settings_are_in_the_key(tmp_path):
    from tea.vlm.standins.heuristic import HeuristicVLM

    assert _key(HeuristicVLM(), tmp_path) == _key(HeuristicVLM(), tmp_path)
    assert _key(HeuristicVLM(centre_tol=0.2), tmp_path) != _key(HeuristicVLM(), tmp_path)


def test_a_secret_a_model_echoes_is_scrubbed_before_it_is_cached(tmp_path):
    """Issue 22: a key echoed in a 200 reply was redacted in steps.jsonl but stored in plain text in the cache."""
    from tea.core import secrets
    key = "sk-test-ECHOED-" + "9" * 24
    secrets.register(key)
    inner = ScriptedChatModel(fn=lambda messages: f"<action>[STOP]</action> my key is {key}", name="scripted:echo")
    m = CachedChatModel(inner, tmp_path)
    assert key in m.chat(_msgs()).text  # the live reply is the model's (the run's writers redact it)
    hit = m.chat(_msgs())
    assert hit.cached and key not in hit.text and "[STOP]" in hit.text
    stored = b"".join(p.read_bytes() for p in tmp_path.rglob("*") if p.is_file())
    assert key.encode() not in stored
