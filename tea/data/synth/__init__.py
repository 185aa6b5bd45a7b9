"""Synthetic A2A-format benchmark with ground-truth traversability (``tea-synth``).

Public API: ``ensure_synthetic``, ``generate_split``, ``main``; GT readers ``load_gt_traversability``,
``load_gt_instances``, ``load_gt_episode``; the landmark palette ``LANDMARK_COLOURS`` and nouns
``LANDMARK_NOUNS`` (in ``tea.data.synth.vocab``, importable without cv2).
"""

from __future__ import annotations

from .gt import ROBOTS, TRAVERSABILITY_RULES, load_gt_episode, load_gt_instances, load_gt_traversability
from .vocab import LANDMARK_COLOURS, LANDMARK_NOUNS, landmark_phrase

__all__ = [
    "ensure_synthetic",
    "generate_split",
    "main",
    "SynthParams",
    "load_gt_episode",
    "load_gt_instances",
    "load_gt_traversability",
    "LANDMARK_COLOURS",
    "LANDMARK_NOUNS",
    "landmark_phrase",
    "ROBOTS",
    "TRAVERSABILITY_RULES",
]


def __getattr__(name):  # the generator (world, renderer, trajectories) is loaded on first use
    if name in ("ensure_synthetic", "generate_split", "main", "SynthParams", "GENERATOR_VERSION", "generate_episode"):
        from . import generate

        return getattr(generate, name)
    raise AttributeError(name)
