"""``repeat=K``: one configuration run K times, each a normal run folder ``<out_dir>/repeat-<k>/`` (k = 0..K-1,
resumable one by one), and ``<out_dir>/summary.json`` over them (``tea.score.repeats``: the mean, the spread between
repeats, the within-run interval) with ``repeats.json`` listing the repeats.

Repeat k runs with ``seed + k`` (anything seeded by it: the random agent, the stand-in's noise) and, when decoding
samples (generation.temperature > 1e-3), ``generation.seed = (generation.seed or seed) + k``: the reply cache keys
on the generation settings, so each repeat is a real new sample (and a rerun of repeat k hits its own replies).
Greedy decoding (the paper's temperature 1e-4) with no seeded component gives the same replies every time: the
repeats share the cache and the run says a repeat is pointless.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Callable

from omegaconf import DictConfig, OmegaConf, open_dict

from tea.core.errors import FatalError
from tea.core.jsonio import atomic_write_json
from tea.score.repeats import repeats_summary
from tea.eval.results import write_summary

log = logging.getLogger("tea")
REPEATS_JSON = "repeats.json"
GREEDY_MAX_T = 1e-3  # tea.vlm.base.GenerationConfig.deterministic's bound


def samples(cfg: DictConfig) -> bool:
    return float(OmegaConf.select(cfg, "generation.temperature", default=0.0) or 0.0) > GREEDY_MAX_T


def seeded(cfg: DictConfig) -> bool:
    """Whether anything but decoding draws from ``seed``: an agent with a seed (random), the stand-in's noise."""
    agent = OmegaConf.select(cfg, "agent", default=None)
    noisy = any(float(OmegaConf.select(cfg, f"{r}.noise", default=0.0) or 0.0) > 0 for r in ("vlm", "llm", "classifier"))
    return (isinstance(agent, DictConfig) and "seed" in agent) or (noisy and samples(cfg))


def pointless(cfg: DictConfig) -> bool:
    return not samples(cfg) and not seeded(cfg)


def repeat_config(cfg: DictConfig, k: int) -> DictConfig:
    """The config of repeat k: its folder and name, seed + k, generation.seed + k when decoding samples."""
    c = cfg.copy()
    with open_dict(c):
        out = Path(str(cfg.out_dir))
        base_seed = int(cfg.get("seed") or 0)
        c.out_dir = str(out / f"repeat-{k}")
        c.name = f"{cfg.name}/repeat-{k}"
        c.seed = base_seed + k
        c.repeat = 1
        if samples(cfg):
            g = cfg.generation.get("seed")
            c.generation.seed = (base_seed if g is None else int(g)) + k
    return c


def run_repeats(cfg: DictConfig, run_one: Callable[[DictConfig], dict[str, Any]]) -> dict[str, Any]:
    """Run the K repeats (``run_one(cfg_k)`` -> its summary); stops at the first interrupted one."""
    k_total = int(cfg.repeat)
    if pointless(cfg):
        log.warning("repeat=%d: greedy decoding (generation.temperature <= %g) and nothing seeded: every repeat gives "
                    "the same replies (they share the reply cache); a repeat is pointless for this configuration. "
                    "Sampled decoding (generation.temperature=1.0) or the stand-in's noise (vlm.noise=0.2 with "
                    "generation.temperature=1.0) makes repeats real samples.", k_total, GREEDY_MAX_T)
    out = Path(str(cfg.out_dir))
    if (out / "run.json").is_file():
        raise FatalError(f"{out} holds a single run (run.json), not repeats: give the repeats another name (name=...)")
    summaries, dirs = [], []
    for k in range(k_total):
        ck = repeat_config(cfg, k)
        log.info("repeat %d of %d -> %s", k + 1, k_total, ck.out_dir)
        s = run_one(ck)
        summaries.append(s)
        dirs.append(f"repeat-{k}")
        if s.get("interrupted") or not s.get("count"):
            return s
    summary = repeats_summary(summaries, dirs, repeat_pointless=pointless(cfg), sampled=samples(cfg))
    summary["name"] = str(cfg.name)
    write_summary(out, summary)
    atomic_write_json(out / REPEATS_JSON, {"repeats": k_total, "dirs": dirs, "pointless": pointless(cfg),
                                           "seeds": [int(cfg.get("seed") or 0) + k for k in range(k_total)]})
    print(format_repeats(summary))
    return summary


def format_repeats(s: dict[str, Any]) -> str:
    def f(x, d=3):
        return "-" if x is None else f"{x:.{d}f}"

    ci = s.get("SR_ci") or [None, None]
    lines = [f"{s.get('name')}: {s['repeats']} repeats of {s.get('count')} episodes"
             + ("  (greedy and unseeded: identical repeats, a repeat is pointless)" if s.get("repeat_pointless") else "")]
    for m, unit in (("SR", ""), ("NE", " m"), ("ISR", "")):
        per = ", ".join(f(v) for v in s.get(f"{m}_repeats") or [])
        lines.append(f"  {m}: mean {f(s.get(m))}{unit}, between-repeat sd {f(s.get(f'{m}_sd'))}; repeats {per}")
    lines.append(f"  within-run SR 95% CI (Wilson, mean over repeats) [{f(ci[0])}, {f(ci[1])}]")
    return "\n".join(lines)


__all__ = ["REPEATS_JSON", "format_repeats", "pointless", "repeat_config", "run_repeats", "samples"]
