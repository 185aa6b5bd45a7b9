"""``manifest.json`` beside run.json: what a reviewer needs to rebuild a cell of a table from this run folder.

run.json already records the config hash, the git commit and dirty flag, the library versions and each prompt's
SHA-256; the manifest adds the SHA-256 of constraints.txt, the split's content digest (per episode and in all:
``tea.data.digest``, cached per split), every seed of the config, the machine (CPU, GPU and driver when
``nvidia-smi`` answers), and at the end of the run what each model reported about itself (the OpenAI-compatible
servers' ``model`` and ``system_fingerprint``; a local model's chat template SHA-256). ``tea-report verify RUN``
recomputes what can be recomputed from it (tea.report.verify).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import tea
from tea.core.jsonio import atomic_write_json
from tea.data.digest import cache_file, split_digest
from tea.eval.results import finished_episode_ids
from tea.runtime.run_folder import plain_config

log = logging.getLogger("tea")

MANIFEST_JSON = "manifest.json"


def constraints_sha256(root: Path | None = None) -> str | None:
    """SHA-256 of the checkout's constraints.txt (None outside a checkout, e.g. an installed wheel)."""
    p = Path(root or Path(tea.__file__).resolve().parent.parent) / "constraints.txt"
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _gpus() -> list[dict[str, str]]:
    """GPUs and driver from ``nvidia-smi`` (nothing heavy imported); [] without one."""
    exe = shutil.which("nvidia-smi")
    if exe is None:
        return []
    try:
        out = subprocess.run([exe, "--query-gpu=name,driver_version,memory.total", "--format=csv,noheader"],
                             capture_output=True, text=True, timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    gpus = []
    for line in out.strip().splitlines():
        parts = [p.strip() for p in line.split(",")]
        if len(parts) == 3:
            gpus.append({"name": parts[0], "driver": parts[1], "memory": parts[2]})
    return gpus


def machine() -> dict[str, Any]:
    return {"system": platform.system(), "release": platform.release(), "machine": platform.machine(),
            "python": platform.python_version(), "cpu": _cpu_model(), "cpu_count": os.cpu_count(), "gpus": _gpus()}


def seeds(cfg: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Every ``seed`` key of the (plain) config, by dotted path."""
    out: dict[str, Any] = {}
    for k, v in cfg.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(seeds(v, key + "."))
        elif str(k) == "seed" or str(k).endswith("_seed"):
            out[key] = v
    return out


def data_digest(root: Path | str, ids: Iterable[str], cache_dir: Path | str | None) -> dict[str, Any]:
    cache = cache_file(cache_dir, root) if cache_dir else None
    return {"root": str(Path(root).resolve()), **split_digest(root, ids, cache)}


def write_manifest(out: Path, cfg: Mapping[str, Any], data_root: Path | str | None, ids: Iterable[str],
                   cache_dir: Path | str | None) -> dict[str, Any]:
    """At the start of a run (after run.json): everything but what the models report (``add_models``). The split
    digest covers the episodes of the folder's selection and any it already holds."""
    manifest = {
        "constraints_sha256": constraints_sha256(),
        "seeds": seeds(cfg),
        "machine": machine(),
        "data": data_digest(data_root, ids, cache_dir) if data_root is not None else None,
        "models": {},
    }
    old = read_manifest(out)
    if old and isinstance(old.get("models"), dict):  # a resumed run keeps what earlier invocations saw
        manifest["models"] = old["models"]
    atomic_write_json(Path(out) / MANIFEST_JSON, manifest)
    return manifest


class RunManifest:
    """The run's own hook (first in the callback list): manifest.json at the start of the run, over the episodes
    the folder holds or will hold (the selection and those finished before), and the models' identities at its end
    (before any tracker uploads the folder). ``model_names``: () -> {role: name} of the roles the agent uses."""

    def __init__(self, components: Any, model_names: Callable[[], Mapping[str, str]]):
        self.components, self.model_names = components, model_names

    def on_run_start(self, run) -> None:
        t = time.perf_counter()
        ids = {ep.episode_id for ep in run.episodes} | set(finished_episode_ids(run.out))
        paths = [Path(ep.path) for ep in run.episodes if getattr(ep, "path", None) is not None]
        cache_dir = run.cfg.cache.dir if run.cfg.get("cache") is not None else None
        write_manifest(run.out, plain_config(run.cfg), paths[0].parent if paths else None, ids, cache_dir)
        log.info("manifest: split digest of %d episodes in %.1f s", len(ids), time.perf_counter() - t)

    def on_run_end(self, run) -> None:
        add_models(run.out, {r: self.components.models[r] for r in self.model_names()})


def read_manifest(out: Path | str) -> dict[str, Any] | None:
    p = Path(out) / MANIFEST_JSON
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def model_identity(model: Any) -> dict[str, Any]:
    """What a model says about itself (its ``identity()`` when it has one), else its name."""
    ident = getattr(model, "identity", None)
    info = ident() if callable(ident) else {}
    return {"name": getattr(model, "name", type(model).__name__), **(info or {})}


def add_models(out: Path, models: Mapping[str, Any]) -> None:
    """At the end of a run: each role's model identity (servers' reported model / system_fingerprint, chat
    template hashes), merged with what earlier invocations of this folder recorded."""
    manifest = read_manifest(out)
    if manifest is None:
        return
    roles = dict(manifest.get("models") or {})
    for role, m in models.items():
        new = model_identity(m)
        old = roles.get(role) or {}
        reported = {json.dumps(r, sort_keys=True) for r in (old.get("reported") or []) + (new.get("reported") or [])}
        roles[role] = {**old, **new, **({"reported": [json.loads(r) for r in sorted(reported)]} if reported else {})}
    manifest["models"] = roles
    atomic_write_json(Path(out) / MANIFEST_JSON, manifest)


__all__ = ["MANIFEST_JSON", "add_models", "constraints_sha256", "data_digest", "machine", "model_identity",
           "read_manifest", "RunManifest", "seeds", "write_manifest"]
