"""What run.json records about the code that made a run: git commit and dirty flag, versions."""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

import tea

# the libraries whose versions can change a result or a file (read from metadata: nothing heavy is imported)
LIBRARIES = ("numpy", "opencv-python", "opencv-python-headless", "opencv-contrib-python",
             "opencv-contrib-python-headless", "pillow", "omegaconf", "hydra-core", "openai", "httpx", "torch", "transformers", "sam2", "wandb", "scikit-image", "tqdm",
             "scipy", "statsmodels", "pycocotools", "urllib3", "tenacity", "accelerate", "peft", "safetensors")


def git_info(start: Path | None = None) -> dict[str, Any] | None:
    """{"commit", "dirty"} of the checkout the package runs from; None when it is not run from a checkout."""
    root = Path(start or Path(tea.__file__).resolve().parent.parent)
    if not (root / ".git").exists():  # an installed wheel: no checkout to describe
        return None
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": bool(status.strip())}


def library_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out
