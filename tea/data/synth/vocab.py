"""Shared vocabulary of the synthetic world: landmark palette, landmark nouns, object classes.

This is the contract with text+pixel agents (the heuristic "VLM"): every landmark an instruction names is
"the <colour> <noun>" with ``colour`` a key of ``LANDMARK_COLOURS`` and ``noun`` a key of ``LANDMARK_NOUNS``,
and that landmark is rendered dominantly in that BGR colour (faces shaded by at most ~35 %). No other object
in the world uses a palette colour: ground, vegetation, sky, people and props are muted. The tables are package
data (``vocab.json``).
"""

from __future__ import annotations

import json
from importlib import resources

from tea.core.types import GROUND_CATEGORIES, SCENES


def package_json(name: str):
    """A table of package data: ``tea/data/synth/{name}.json``."""
    return json.loads(resources.files(__package__).joinpath(f"{name}.json").read_text(encoding="utf-8"))


_WORDS = package_json("vocab")

# Saturated BGR colours, far from soil browns, vegetation greens, greys and the pale sky.
LANDMARK_COLOURS: dict[str, tuple[int, int, int]] = {k: tuple(v) for k, v in _WORDS["landmark_colours"].items()}

# Landmark noun -> GT object class (what the object is, for traversability rules).
LANDMARK_NOUNS: dict[str, str] = _WORDS["landmark_nouns"]

# Plural nouns take "are" in generated text ("the red sunflower pots are ...").
PLURAL_NOUNS: frozenset[str] = frozenset({"sunflower pots", "flower pots"})

# Which landmark nouns fit which scene class.
SCENE_LANDMARKS: dict[str, tuple[str, ...]] = {k: tuple(v) for k, v in _WORDS["scene_landmarks"].items()}

# Ground classes: the four A2A ground categories plus water (never an episode's category).
GROUND_CLASSES: tuple[str, ...] = GROUND_CATEGORIES + ("water",)

# Every GT class name. Stuff classes first; ``sky``/``ceiling``/``far_background`` are "unknown" (255).
UNKNOWN_CLASSES: tuple[str, ...] = ("sky", "ceiling", "far_background")
OBJECT_CLASSES: tuple[str, ...] = tuple(_WORDS["object_classes"])
ALL_CLASSES: tuple[str, ...] = UNKNOWN_CLASSES + GROUND_CLASSES + OBJECT_CLASSES

# Per-scene mix of the episode ground category (probabilities in GROUND_CATEGORIES order).
SCENE_GROUND_MIX: dict[str, tuple[float, ...]] = {k: tuple(v) for k, v in _WORDS["scene_ground_mix"].items()}

# How instructions name the ground the robot walks on, and the rest of their phrases (``instructions.py``).
GROUND_PHRASES: dict[str, tuple[str, ...]] = {k: tuple(v) for k, v in _WORDS["ground_phrases"].items()}
INSTRUCTION_PHRASES: dict[str, list[str]] = _WORDS["instructions"]

assert set(SCENE_LANDMARKS) == set(SCENES) == set(SCENE_GROUND_MIX)


def landmark_phrase(colour: str, noun: str) -> str:
    """The one way instructions refer to a landmark."""
    return f"the {colour} {noun}"
