"""``shard=i/n``: a deterministic split of the selected episodes, so n machines (or SLURM array tasks) each run
one part of a run and ``tea-merge`` joins the parts.

Shard ``i`` gets ``sorted(ids)[i::n]`` of the selection's ids (``dataset.scenes`` / ``ids`` / ``limit``, the same in
every shard; broken episodes included, so each is reported by exactly one shard): disjoint, covering the selection,
sizes within one. Each writes ``<out_dir>/shard-<i>-of-<n>/``; ``shard`` is result-neutral, so every shard's
run.json carries the same config hash. ``shards=N`` on a multirun's command line stands for ``shard=0/N,...,N-1/N``
(``expand_shards``, applied before Hydra parses the line); at the multirun's end ``tea.runtime.merge.MergeShards``
merges each job folder whose N shard folders are all there.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

from tea.core.records import ErrorRecord

_SPEC = re.compile(r"\s*(\d+)\s*/\s*(\d+)\s*")


def parse_shard(spec: Any) -> tuple[int, int] | None:
    """``None``/``""`` -> None (no sharding); ``"i/n"`` (0 <= i < n) -> (i, n); else ValueError naming the value."""
    if spec is None or (isinstance(spec, str) and spec.strip() in ("", "null", "none", "None")):
        return None
    m = _SPEC.fullmatch(str(spec))
    if not m:
        raise ValueError(f"shard={spec!r}: expected 'i/n' with 0 <= i < n (e.g. shard=0/4), or null")
    i, n = int(m.group(1)), int(m.group(2))
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"shard={spec!r}: needs n >= 1 and 0 <= i < n (the shards of n=4 are 0/4 .. 3/4)")
    return i, n


_SHARDS = re.compile(r"\+{0,2}shards=(.*)")


def expand_shards(argv: Sequence[str]) -> list[str]:
    """The command line with ``shards=N`` (or ``+shards=N``) replaced by ``shard=0/N,...,N-1/N``; unchanged when
    it has none. ValueError (one line) for a bad N, for ``shards`` without ``-m``/``--multirun``, or with ``shard=``."""
    found = [a for a in argv if _SHARDS.fullmatch(a)]
    if not found:
        return list(argv)
    if len(found) > 1:
        raise ValueError(f"shards= given {len(found)} times ({' '.join(found)}); give it once")
    value = _SHARDS.fullmatch(found[0]).group(1).strip()
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"{found[0]}: expected a whole number of shards >= 1 (e.g. shards=4)")
    if not any(a in ("-m", "--multirun", "hydra.mode=MULTIRUN") for a in argv):
        raise ValueError(f"{found[0]} launches one job per shard: run it as a multirun, "
                         f"python run.py -m {found[0]} ... (with hydra/launcher=tea_slurm or tea_ray)")
    if any(re.fullmatch(r"[+~]{0,2}shard=.*", a) for a in argv):
        raise ValueError(f"{found[0]} and shard= both given: shards=N runs every shard, shard=i/n one of them")
    n = int(value)
    spec = "shard=" + ",".join(f"{i}/{n}" for i in range(n))
    return [spec if a == found[0] else a for a in argv]


def shard_ids(ids: Sequence[str], index: int, count: int) -> list[str]:
    """The ids of shard ``index`` of ``count``: every ``count``-th of the sorted ids, from the ``index``-th."""
    return sorted(set(ids))[index::count]


def select_shard(dataset, spec: Any):
    """The ``Dataset`` restricted to one shard (episodes and broken-episode errors); unchanged for no shard."""
    p = parse_shard(spec)
    if p is None:
        return dataset
    keep = set(shard_ids(dataset_ids(dataset), *p))
    return replace(dataset, episodes=[ep for ep in dataset.episodes if ep.episode_id in keep],
                   errors=[e for e in dataset.errors if error_episode(e, dataset.root) in keep])


def error_episode(error, root) -> str:
    """The episode a dataset error is about: the id the reader gave it (``EpisodeError.episode``), else the first
    folder of its path under ``root`` (the path may be a file inside the episode, e.g. its ``info.json``)."""
    if getattr(error, "episode", None):
        return str(error.episode)
    path = Path(error.path)
    try:
        return path.relative_to(root).parts[0]
    except (ValueError, IndexError):
        return path.name


SELECTION_KEYS = ("scenes", "ids", "limit")


def selection_settings(dataset_cfg: Any) -> dict[str, Any]:
    """``dataset.scenes`` / ``ids`` / ``limit`` as plain values (lists sorted: their order selects nothing)."""

    def norm(v):
        if v is None or isinstance(v, (int, float)):
            return v
        return sorted([str(v)] if isinstance(v, str) else [str(x) for x in v])

    get = dataset_cfg.get if hasattr(dataset_cfg, "get") else (lambda k: None)
    return {k: norm(get(k)) for k in SELECTION_KEYS}


def ids_digest(ids: Sequence[str]) -> str:
    return hashlib.sha256("\n".join(sorted(set(ids))).encode()).hexdigest()[:16]


def load_error_rows(dataset) -> list[dict[str, Any]]:
    """errors.json rows of a dataset's broken episodes (skipped at load), in dataset order."""
    return [ErrorRecord(error_episode(e, dataset.root), str(e.path), e.reason, kind="data", stage="load").to_json()
            for e in dataset.errors]


def dataset_ids(dataset) -> list[str]:
    """Every episode id a (sharded) dataset holds, broken ones included: what a shard is assigned."""
    return [ep.episode_id for ep in dataset.episodes] + [error_episode(e, dataset.root) for e in dataset.errors]


def selection_record(dataset_cfg: Any, dataset) -> dict[str, Any]:
    """What a run folder records about its selection (run.json ``selection``): the settings, and the count and
    digest of the episode ids it was given (after its shard), so ``tea-merge`` can check that shards split one
    selection."""
    ids = dataset_ids(dataset)
    return {**selection_settings(dataset_cfg), "episodes": len(set(ids)), "ids_digest": ids_digest(ids)}
