"""Folder names from the command line.

- A single run: ``<experiment>-<dataset>-<vlm>-<segmenter>`` plus the result-changing overrides of the command line
  in Hydra's ``override_dirname`` style (``...-superpixel,alarm.tau_plus=0.3``): a one-off change gets its own
  folder and resumes it when repeated. Left out: what the code declares ``NEUTRAL`` (``tea.runtime.settings``, the
  keys the resume check leaves out), ``hydra.*``, paths, the groups already in the name, secret-looking keys.
- A multirun under ``results/sweeps/``: ``sweep_name=``, else the swept keys plus a hash of the sweep's
  result-changing overrides (two grids over the same keys never share a folder, a grid resumes its own), else a
  timestamp; resolved once and pinned for every job (``PinSweepDir``).
conf/config.yaml names them as the resolvers ``tea_run_overrides`` and ``tea_sweep_dir`` (``register_resolvers``).
"""

from __future__ import annotations

import hashlib
import time
from typing import Any, Iterable

from hydra.experimental.callback import Callback
from omegaconf import OmegaConf, open_dict, read_write

from tea.core import secrets
from tea.experiments.sweep import swept_keys_of
from tea.runtime.settings import TARGET_GROUPS, neutral_keys, neutral_paths

# result-changing, yet not part of a folder name: the groups the base name spells out (their choice, not their
# keys: vlm.model= stays), paths, the name itself
_GROUPS_IN_NAME = ("experiment", "dataset", "vlm", "segmenter")
_NOT_IN_NAME = ("name", "out_dir", "dataset.root", "cache.dir")
VALUE_MAX = 40  # a longer override value is shortened to its start plus a short hash
SUFFIX_MAX = 160  # the whole suffix too (a folder name stays well under the file system's 255 bytes)


def _key(override: str) -> str:
    return override.partition("=")[0].lstrip("+~").replace("/", ".")


def _under(key: str, paths: Iterable[str]) -> bool:
    return any(key == p or key.startswith(p + ".") for p in paths)


def _digest(text: str, n: int = 8) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:n]


def result_neutral(key: str, mode: str | None = None, neutral: Iterable[str] | None = None) -> bool:
    """Whether an override of ``key`` leaves every episode's result as it is (or is already in the base name).
    ``neutral``: the config's neutral keys (``tea.runtime.settings.neutral_paths``); without it, those of the
    shipped components (``neutral_keys``)."""
    if key == "hydra" or key.startswith("hydra.") or key in _GROUPS_IN_NAME or _under(key, _NOT_IN_NAME) \
            or _under(key, neutral_keys() if neutral is None else neutral):
        return True
    if mode != "closed_loop" and _under(key, ("sim",)):
        return True  # the simulator's settings change no open-loop result
    return secrets.is_secret_key(key)


def _short_value(value: str) -> str:
    if len(value) <= VALUE_MAX:
        return value
    return f"{value[:VALUE_MAX - 9]}~{_digest(value)}"


def run_overrides(overrides: Iterable[Any], mode: str | None = None, run_suffixes: Iterable[str] = (),
                  neutral: Iterable[str] | None = None) -> str:
    """The result-changing ``key=value`` overrides, sorted and joined by commas (``""`` when there are none);
    ``mode=`` is left out when the base name already carries its suffix (``-closed_loop``)."""
    kept = []
    for o in overrides or ():
        o = str(o)
        key = _key(o)
        value = o.partition("=")[2]
        if result_neutral(key, mode, neutral) or (key == "mode" and value in set(run_suffixes)):
            continue
        kept.append(o)
    if not kept:
        return ""
    # secrets.override_dirname: secret-looking keys and URL credentials out, "/" encoded, float noise rounded
    parts = [p.partition("=")[0] + "=" + _short_value(p.partition("=")[2])
             for p in secrets.override_dirname(kept).split(",") if p]
    text = ",".join(parts)
    if len(text) > SUFFIX_MAX:
        text = f"{text[:SUFFIX_MAX - 9]}~{_digest(text)}"
    return text


def _neutral_of(root: Any) -> set[str]:
    """The composed config's neutral keys (its groups' targets' own included), and the shipped components'. Only
    the ``_target_`` values are read: the name is resolved whenever it is read, so this stays cheap."""
    plain: dict[str, Any] = {}
    for key in ("dataset.root", *TARGET_GROUPS):
        target = OmegaConf.select(root, f"{key}._target_", default=None, throw_on_resolution_failure=False)
        if isinstance(target, str):
            *parents, last = key.split(".")
            node = plain
            for p in parents:
                node = node.setdefault(p, {})
            node[last] = {"_target_": target}
    return neutral_paths(plain) | neutral_keys()


def _run_overrides_resolver(overrides: Any, *, _root_: Any) -> str:
    mode = OmegaConf.select(_root_, "mode", default=None)
    suffixes = OmegaConf.select(_root_, "sim.run_suffix", default=None) or {}
    text = run_overrides(list(overrides or ()), None if mode is None else str(mode), [str(k) for k in suffixes],
                         _neutral_of(_root_))
    return f",{text}" if text else ""


# --------------------------------------------------------------------------- multirun folders


def sweep_folder_name(overrides: Iterable[str], params: dict[str, Any] | None = None,
                      neutral: Iterable[str] | None = None) -> str:
    """``<swept keys>-<hash of the sweep's result-changing overrides>``, or a timestamp when nothing is swept."""
    keys = swept_keys_of(overrides, params)
    if not keys:
        return time.strftime("multirun-%Y-%m-%d_%H-%M-%S")
    changing = [str(o) for o in overrides or () if not result_neutral(_key(str(o)), None, neutral)
                or str(o).startswith("hydra.sweeper.params.")]
    changing += [f"{k}={v}" for k, v in (params or {}).items()]
    name = ",".join(secrets.override_dirname([f"{k}=" for k in sorted(keys)]).replace("=", "").split(","))
    if len(name) > SUFFIX_MAX:
        name = f"{name[:SUFFIX_MAX - 9]}~{_digest(name)}"
    return f"{name}-{_digest(secrets.scrub(','.join(sorted(changing))), 6)}"


def _sweep_dir_resolver(sweep_name: Any, *, _root_: Any) -> str:
    if sweep_name not in (None, "", "None", "null"):
        return str(sweep_name)
    overrides = OmegaConf.select(_root_, "hydra.overrides.task", default=None) or []
    params = OmegaConf.select(_root_, "hydra.sweeper.params", default=None)
    params = OmegaConf.to_container(params, resolve=True) if params is not None else None
    return sweep_folder_name(list(overrides), params, _neutral_of(_root_))


class PinSweepDir(Callback):
    """Hydra callback: the multirun's folder is resolved once, from the sweep's own overrides, and handed to every
    job as a ``hydra.sweep.dir`` override (a job's config is composed from its single values, which would name
    another folder, and a timestamp would differ between jobs)."""

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        with read_write(config.hydra), open_dict(config.hydra):
            sweep_dir = str(config.hydra.sweep.dir)
            config.hydra.sweep.dir = sweep_dir
            quoted = sweep_dir.replace("\\", "\\\\").replace("'", "\\'")
            config.hydra.overrides.hydra.append(f"hydra.sweep.dir='{quoted}'")


def register_resolvers() -> None:
    secrets.register_resolvers()
    if not OmegaConf.has_resolver("tea_run_overrides"):
        OmegaConf.register_new_resolver("tea_run_overrides", _run_overrides_resolver)
    if not OmegaConf.has_resolver("tea_sweep_dir"):
        OmegaConf.register_new_resolver("tea_sweep_dir", _sweep_dir_resolver)
