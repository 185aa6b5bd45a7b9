"""Evidence of TEA steps, for case studies: per kept step, ``evidence/<time>/`` holds the frame, the segment
overlays, the map with the zone drawn, both thoughts, S+ and S- (written on a writer thread)."""

from __future__ import annotations

import copy
from pathlib import Path

import cv2

from tea.callbacks.base import Callback
from tea.core.jsonio import atomic_write_json
from tea.method.tea_module import draw_zone
from tea.core.types import Frame

MODES = ("alarm", "tea", "none")


def save_evidence(ep_dir: Path, episode, rec, tea_cfg, frame=None) -> None:
    """``frame`` is the ``tea.core.types.Frame`` the agent saw (default: the episode's recorded frame). Bytes that exist
    already are written as they are (the A2A frame's own JPEG; an overlay already encoded at the same JPEG quality);
    everything else is encoded here."""
    res = rec.tea_result
    out = ep_dir / "evidence" / rec.time.replace("'", "_")
    out.mkdir(parents=True, exist_ok=True)
    frame = episode.frame(rec.tick) if frame is None else frame
    (out / "image.jpg").write_bytes(frame.encoded("jpeg", 92)[0])  # an A2A JPEG: its own bytes
    for i, o in enumerate(map(Frame.of, res.overlays or []), start=1):  # the bytes sent when JPEG, else encoded now
        (out / f"segment_{i:02d}.jpg").write_bytes((o.existing_encoding("jpeg") or o.encoded("jpeg", 85))[0])
    cv2.imwrite(str(out / "map.png"), draw_zone(res.map_image, tea_cfg.t_z, tea_cfg.b_z, tea_cfg.h_z),
                [cv2.IMWRITE_PNG_COMPRESSION, 1])
    atomic_write_json(out / "evidence.json", {
        "episode_id": episode.episode_id, "time": rec.time, "tick": rec.tick,
        "decided": rec.decision.action, "decision_thought": rec.decision.thought,
        "alarm": rec.alarm, "s_plus": rec.s_plus, "s_minus": rec.s_minus,
        "tea_thought": rec.tea_thought, "positive": res.tmap.positive, "negative": res.tmap.negative,
        "final": rec.action, "rethink_thought": rec.rethink.thought if rec.rethink else None,
    })


class EvidenceImages(Callback):
    """``save``: alarm (steps whose alarm fired) | tea (every TEA step) | none; at most ``max_per_episode``."""

    def __init__(self, save: str = "alarm", max_per_episode: int = 50):
        if save not in MODES:
            raise ValueError(f"save must be one of {MODES}, got {save!r}")
        self.save, self.max = save, int(max_per_episode)

    def on_episode_start(self, run, episode) -> None:
        episode.state["evidence"] = 0

    def on_step(self, run, episode, step) -> None:
        if step.tea_result is None or self.save == "none" or episode.state["evidence"] >= self.max:
            return
        if self.save == "tea" or bool(step.alarm):
            episode.submit(save_evidence, episode.folder, episode.episode, copy.copy(step), run.tea,
                           episode.frames.image(step.tick))
            episode.state["evidence"] += 1
