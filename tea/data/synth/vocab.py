"""Shared vocabulary of the synthetic world: landmark palette, landmark nouns, object classes.

This is the contract with text+pixel agents (the heuristic "VLM"): every landmark an instruction names is
"the <colour> <noun>" with ``colour`` a key of ``LANDMARK_COLOURS`` and ``noun`` a key of ``LANDMARK_NOUNS``,
and that landmark is rendered dominantly in that BGR colour (faces shaded by at most ~35 %). No other object
in the world uses a palette colour: ground, vegetation, sky, people and props are muted.
"""

from __future__ import annotations

from tea.core.types import GROUND_CATEGORIES, SCENES

# Saturated BGR colours, far from soil browns, vegetation greens, greys and the pale sky.
LANDMARK_COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (30, 30, 215),
    "blue": (200, 80, 20),
    "yellow": (20, 215, 240),
    "orange": (10, 120, 250),
    "purple": (150, 40, 130),
    "pink": (180, 110, 250),
}

# Landmark noun -> GT object class (what the object is, for traversability rules).
LANDMARK_NOUNS: dict[str, str] = {
    "bench": "bench",
    "sunflower pots": "flower_pot",
    "flower pots": "flower_pot",
    "barrel": "barrel",
    "water tank": "tank",
    "shed": "building",
    "cart": "cart",
    "signboard": "sign",
    "car": "vehicle",
    "gate": "gate",
}

# Plural nouns take "are" in generated text ("the red sunflower pots are ...").
PLURAL_NOUNS: frozenset[str] = frozenset({"sunflower pots", "flower pots"})

# Which landmark nouns fit which scene class.
SCENE_LANDMARKS: dict[str, tuple[str, ...]] = {
    "farm": ("barrel", "water tank", "shed", "cart", "signboard", "gate"),
    "greenhouse": ("sunflower pots", "flower pots", "barrel", "cart", "signboard", "bench"),
    "forest": ("signboard", "barrel", "shed", "bench", "cart"),
    "mountain": ("signboard", "shed", "barrel", "gate", "water tank"),
    "garden": ("bench", "sunflower pots", "flower pots", "signboard", "shed"),
    "village": ("car", "bench", "shed", "signboard", "barrel", "gate", "flower pots"),
}

# Ground classes: the four A2A ground categories plus water (never an episode's category).
GROUND_CLASSES: tuple[str, ...] = GROUND_CATEGORIES + ("water",)

# Every GT class name. Stuff classes first; ``sky``/``ceiling``/``far_background`` are "unknown" (255).
UNKNOWN_CLASSES: tuple[str, ...] = ("sky", "ceiling", "far_background")
OBJECT_CLASSES: tuple[str, ...] = (
    "crop",
    "plant_clump",
    "tree",
    "flower_pot",
    "bench",
    "fence",
    "person",
    "rock",
    "building",
    "table",
    "barrel",
    "tank",
    "cart",
    "sign",
    "vehicle",
    "gate",
)
ALL_CLASSES: tuple[str, ...] = UNKNOWN_CLASSES + GROUND_CLASSES + OBJECT_CLASSES

# Per-scene mix of the episode ground category (probabilities in GROUND_CATEGORIES order).
SCENE_GROUND_MIX: dict[str, tuple[float, float, float, float]] = {
    "farm": (0.05, 0.50, 0.15, 0.30),
    "greenhouse": (0.75, 0.20, 0.0, 0.05),
    "forest": (0.0, 0.55, 0.25, 0.20),
    "mountain": (0.05, 0.50, 0.15, 0.30),
    "garden": (0.45, 0.05, 0.50, 0.0),
    "village": (0.75, 0.20, 0.05, 0.0),
}

# How instructions name the ground the robot walks on.
GROUND_PHRASES: dict[str, tuple[str, ...]] = {
    "paved_road": ("the road", "the paved path", "the cement path", "the concrete walkway"),
    "dirt": ("the dirt path", "the soil path", "the muddy track", "the dirt road"),
    "meadow": ("the grass", "the lawn", "the grassy path", "the meadow"),
    "sparse_plant": ("the young plants", "the seedlings", "the sparse plants", "the low weeds"),
}

assert set(SCENE_LANDMARKS) == set(SCENES) == set(SCENE_GROUND_MIX)


def landmark_phrase(colour: str, noun: str) -> str:
    """The one way instructions refer to a landmark."""
    return f"the {colour} {noun}"
