"""scripts/gpu_check.py: without a GPU it says so and exits 0; ``--tiny --device cpu`` runs every case's code path
(the random Qwen2.5-VL through the hf backend unbatched and batched, SAM 2.1 mask generation, fine-tuning with and
without the cached encoder in bf16 and fp32) and prints the table and the machine-readable last line."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "gpu_check.py"


@pytest.fixture(scope="module")
def gpu_check():
    spec = importlib.util.spec_from_file_location("gpu_check", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["gpu_check"] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("gpu_check", None)


def _last(out: str) -> dict[str, str]:
    line = out.strip().splitlines()[-1]
    assert line.startswith("gpu_check "), line
    return dict(kv.split("=", 1) for kv in line.split()[1:])


def test_without_a_gpu_it_says_so_and_exits_0(gpu_check, monkeypatch, capsys):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert gpu_check.main([]) == 0
    out = capsys.readouterr().out
    assert "no GPU present" in out and _last(out) == {"device": "none", "ok": "true"}
    assert gpu_check.main(["--device", "cuda"]) == 2  # asked for a GPU that is not there: an error, not a pass


def test_tiny_cpu_runs_every_case(gpu_check, tmp_path, capsys):
    assert gpu_check.main(["--tiny", "--device", "cpu", "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    kv = _last(out)
    assert kv["device"] == "cpu" and kv["ok"] == "true" and "failed" not in kv
    keys = ["hf_unbatched_rps", "hf_batch8_rps", "hf_batch16_rps", "sam2_fps", "ft_cached_bf16_ips",
            "ft_uncached_bf16_ips", "ft_cached_fp32_ips", "ft_uncached_fp32_ips"]
    for k in keys:
        assert float(kv[k]) > 0, k
    assert kv["hf_identical"] == "true"  # greedy: the same replies batched and unbatched
    rows = json.loads((tmp_path / "r.json").read_text())["rows"]
    assert {r["key"] for r in rows} >= set(keys) | {"hf_identical"}
    for setting in ("unbatched", "batched 8", "batched 16", "cached encoder, bf16", "encoder every step, fp32"):
        assert setting in out  # the table


def test_the_vlm_has_qwen25_vl_7b_sizes(gpu_check):
    """The real-size model on the meta device (no memory): Qwen2.5-VL-7B's 8.29 B parameters, and a tokenizer of
    the real vocabulary size in which every id decodes to its own text (equal replies are equal tokens)."""
    tok = gpu_check.qwen_tokenizer(gpu_check.QWEN_7B_REGULAR_TOKENS)
    model = gpu_check.random_qwen(tok, tiny=False, device="meta", dtype="bfloat16")
    n = sum(p.numel() for p in model.parameters())
    assert 8.25e9 < n < 8.33e9, n
    assert model.config.text_config.num_hidden_layers == 28 and model.config.vision_config.depth == 32
    assert len(tok) <= model.config.text_config.vocab_size
    assert tok.decode([151000]) != tok.decode([151001]) and tok.decode([151000, 151001]) == "t151000t151001"
