"""Build the chat models of a run from Hydra configs, one instance per distinct config.

Roles (decision-maker, classifier, planner, ...) whose resolved configs are equal get the *same* object, so local
weights load once. Replies are cached under ``<cache root>/replies/`` (the root is shared with other caches).
Each config is a ``_target_`` node (``conf/vlm/*.yaml``); three optional keys are taken out before
instantiation and configure the reply cache for that role:

- ``cache_dir``: cache root for this role (``None``/absent: the ``cache_dir`` argument of ``build_models``);
- ``cache``: ``false`` turns the cache off for this role (default ``true`` when a cache folder is known);
- ``batching``: dynamic batching across episodes (``tea.vlm.scheduler``): absent/``null`` = on for backends that
  declare ``dynamic_batching`` (the local ``hf`` backend), ``false`` = off, ``true`` = on for any backend.
  One scheduler per backend instance, so every role sharing the instance shares its batches.

A role may also be given as a string naming another role (``{"classifier": "vlm"}``) or as a ready ``ChatModel``.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any, Mapping

from omegaconf import DictConfig, OmegaConf

from tea.core.batching import EPISODES
from tea.vlm.base import ChatModel
from tea.vlm.cache import CachedChatModel
from tea.vlm.scheduler import ScheduledChatModel, wants_batching

log = logging.getLogger(__name__)

REPLIES_SUBDIR = "replies"


def build_models(
    cfgs: Mapping[str, Any],
    cache_dir: str | os.PathLike | None = None,
    cache: bool = True,
    expected: Any = None,
) -> dict[str, ChatModel]:
    """Instantiate each role's model; equal configs share one instance.

    Args:
        cfgs: role -> ``_target_`` config (DictConfig or dict), role name (alias), or a ``ChatModel``; ``None``
            entries are skipped.
        cache_dir: default cache root for every role (a role's own ``cache_dir`` wins); replies go to
            ``<root>/replies/``. ``None``: no reply cache.
        cache: default on/off for the cache (a role's own ``cache`` wins).
        expected: -> callers that could submit now, for the schedulers' early flush (default: the episodes in
            flight in this process, ``tea.core.batching.EPISODES``).
    Returns:
        role -> model (a ``CachedChatModel`` around the backend where a cache is configured).
    """
    from hydra.utils import instantiate

    inner_by_cfg: dict[str, Any] = {}  # backend config -> backend instance
    outer_by_cfg: dict[str, Any] = {}  # backend config + cache settings -> what the role gets
    scheduled: dict[str, Any] = {}  # backend config -> its batching scheduler
    out: dict[str, ChatModel] = {}
    aliases: dict[str, str] = {}
    for role, cfg in cfgs.items():
        if cfg is None:
            continue
        if isinstance(cfg, str):
            aliases[role] = cfg
            continue
        if not isinstance(cfg, (Mapping, DictConfig)):
            if not isinstance(cfg, ChatModel):
                raise TypeError(f"a model config must be a mapping with _target_, got {type(cfg).__name__}")
            out[role] = cfg
            continue
        # resolved (${oc.env:...}); a plain dict may hold DictConfig leaves or interpolations: through OmegaConf
        d = OmegaConf.to_container(cfg if isinstance(cfg, DictConfig) else OmegaConf.create(dict(cfg)), resolve=True)
        if "_target_" not in d:
            raise ValueError(f"model config for role {role!r} has no _target_: {sorted(d)}")
        role_dir = d.pop("cache_dir", None)
        role_on = d.pop("cache", None)
        batching = d.pop("batching", None)
        key = json.dumps(d, sort_keys=True, default=str)
        if key not in inner_by_cfg:
            inner_by_cfg[key] = instantiate(d, _convert_="all")
            log.debug("configured model %s for role %s (checked and loaded by the pre-flight)",
                      getattr(inner_by_cfg[key], "name", "?"), role)
        inner = inner_by_cfg[key]
        if batching is None:
            batching = wants_batching(inner)
        if batching:
            if key not in scheduled:  # one scheduler per backend instance
                scheduled[key] = ScheduledChatModel(inner, expected=EPISODES if expected is None else expected)
            inner = scheduled[key]
        key = key + ("\x00batched" if batching else "")
        folder = role_dir if role_dir is not None else cache_dir
        enabled = bool(cache if role_on is None else role_on)
        if folder is None or not enabled:
            out[role] = inner
            continue
        folder = Path(folder) / REPLIES_SUBDIR
        okey = key + "\x00" + os.fspath(folder)
        if okey not in outer_by_cfg:
            outer_by_cfg[okey] = CachedChatModel(inner, folder, enabled=True)
        out[role] = outer_by_cfg[okey]
    for role, target in aliases.items():
        seen = {role}
        while target in aliases and target not in seen:  # follow alias chains (a -> b -> c)
            seen.add(target)
            target = aliases[target]
        if target not in out:
            raise KeyError(f"role {role!r} refers to {target!r}, which is not a configured model role")
        out[role] = out[target]
    return out
