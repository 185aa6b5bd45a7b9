"""Small shared pieces: tolerant tag parsing, secrets redaction, the disk cache, prompts, tick arithmetic."""

import pytest

from tea.method import prompts
from tea.core.cache import DiskCache, key_of
from tea.core.parsing import normalize_action, parse_number_list, tag_contents
from tea.core import secrets
from tea.core.secrets import REDACTED, redact
from tea.core.types import format_time, frame_name, parse_time, tick_time, ticks_until, time_to_tick, to_ms


@pytest.mark.parametrize("t,k", [(0.0, 0), (0.6, 3), (12.4, 62), (0.2 * 3, 3), (0.1 + 0.2 + 0.3, 3), (999.8, 4999)])
def test_ticks_are_float_safe(t, k):
    assert time_to_tick(t) == k and to_ms(tick_time(k)) == to_ms(t)


def test_time_strings():
    assert format_time(62) == "12'4" and parse_time("12'4") == 62 and frame_name(3) == "frame_0'6.jpg"
    assert ticks_until(14.03) == 70 and ticks_until(14.0) == 70 and ticks_until(13.99) == 69
    with pytest.raises(ValueError):
        parse_time("12'3")
    with pytest.raises(ValueError):
        time_to_tick(0.1)


def test_tag_contents_handles_unclosed_and_repeated():
    assert tag_contents("<a>1</a><a>2", "a") == ["1", "2"]
    assert tag_contents("<b>x</b>", "a") == []
    assert tag_contents("<think><a>draft</a></think><a>real</a>", "a") == ["real"]


@pytest.mark.parametrize("s,a", [("[STOP]", "[STOP]"), ("stop", "[STOP]"), ("rotate left", "[LEFT ROTATE]"),
                                 ("TURN_RIGHT", "[RIGHT ROTATE]"), ("move ahead", "[FORWARD]"), ("", None), ("fly", None)])
def test_normalize_action(s, a):
    assert normalize_action(s) == a


def test_number_lists():
    assert parse_number_list("1, 2 and 5") == ([1, 2, 5], [])
    assert parse_number_list("None") == ([], [])
    assert parse_number_list(None)[1] == ["missing tag"]
    assert parse_number_list("the road")[1]


def test_redact_keeps_env_names_and_hides_values():
    cfg = {"vlm": {"api_key_env": "OPENAI_API_KEY", "api_key": "sk-123456", "model": "m"}, "token": "abc", "x": [{"password": "p"}]}
    r = redact(cfg)
    assert r["vlm"]["api_key_env"] == "OPENAI_API_KEY" and r["vlm"]["api_key"] == REDACTED
    assert r["token"] == REDACTED and r["x"][0]["password"] == REDACTED and r["vlm"]["model"] == "m"
    secrets.register("sk-123456")
    assert secrets.scrub("key=sk-123456!") == f"key={REDACTED}!"


def test_disk_cache_roundtrip_and_corruption(tmp_path):
    c = DiskCache(tmp_path, "ns")
    k = key_of("a", b"b")
    assert c.get_json(k) is None
    c.put_json(k, {"x": 1})
    assert c.get_json(k) == {"x": 1} and c.stats() == {"hits": 1, "misses": 1}
    c.store.put(f"{k}.json", b"{torn")  # a whole record that is not JSON: a miss
    assert c.get_json(k) is None
    off = DiskCache(None, "ns")
    off.put_json(k, 1)
    assert off.get_json(k) is None
    assert key_of("ab", "c") != key_of("a", "bc")


def test_prompts_render_and_hash():
    assert "$instruction" not in prompts.render("stl_user", instruction="go")
    with pytest.raises(KeyError, match="needs a value"):
        prompts.render("stl_user")
    with pytest.raises(FileNotFoundError):
        prompts.load("nope")
    assert len(prompts.digest("classify_system")) == 64
    # the classifier's system prompt is the paper's
    assert prompts.load("classify_system").startswith(
        "You are an expert in agricultural robot navigation. Your task is to understand both the robot identity "
        "and the scene images, to classify each candidate segment as either traversable or non-traversable for this robot.")


def test_number_ranges_and_percentages():
    assert parse_number_list("1-3, 5 (about 40%)") == ([1, 2, 3, 5], [])
    assert parse_number_list("2 to 4") == ([2, 3, 4], [])


def test_config_hash_ignores_result_neutral_settings():
    from tea.runtime.run_folder import config_hash

    a = {"seed": 0, "cache": {"dir": "x"}, "dataset": {"root": {"workers": 2, "seed": 0}, "limit": None}}
    b = {"seed": 0, "cache": {"dir": "y"}, "dataset": {"root": {"workers": 1, "seed": 0}, "limit": 3}}
    c = {"seed": 0, "cache": {"dir": "y"}, "dataset": {"root": {"workers": 1, "seed": 1}, "limit": 3}}
    assert config_hash(a) == config_hash(b) != config_hash(c)
