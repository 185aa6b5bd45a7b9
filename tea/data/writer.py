"""Write episodes in the exact A2A on-disk format (used by the synthetic generator and by tests)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from tea.core.jsonio import atomic_write_json
from tea.core.types import LabelSpan, frame_name


def write_episode(
    root: Path,
    episode_id: str,
    instruction: str,
    length: float,
    labels: Iterable[LabelSpan],
    frames: Mapping[int, np.ndarray] | None = None,
    extra_info: Mapping[str, Any] | None = None,
    jpeg_quality: int = 90,
) -> Path:
    """Write ``{root}/{episode_id}/info.json``, ``label.json`` and ``frames/frame_S'D.jpg`` (tick -> BGR image)."""
    import cv2

    ep = Path(root) / episode_id
    (ep / "frames").mkdir(parents=True, exist_ok=True)
    info = {"episode_id": episode_id, "instruction": instruction, "length": float(length)}
    info.update(extra_info or {})
    atomic_write_json(ep / "info.json", info)
    atomic_write_json(ep / "label.json", [{"time_range": [s.start, s.end], "action": s.action} for s in labels])
    for k, img in (frames or {}).items():
        ok = cv2.imwrite(str(ep / "frames" / frame_name(k)), img, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        if not ok:
            raise OSError(f"could not write frame {k} of {episode_id}")
    return ep
