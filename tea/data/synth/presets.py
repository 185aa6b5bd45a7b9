"""Split presets: a benchmark's size and its mix of scenes, ground categories and subtask counts.

``a2a`` is A2A's shape: 1,560 episodes, 260 in each of the six scenes; its ground-category and subtask-count quotas
are derived from the paper's tables (docs/performance.md, "A2A-scale synthetic split", shows the working). Within a
scene, episode ``n`` gets the ``n``-th entry of a seeded shuffle of the scene's ground list and, independently, of
its subtask-count list: the counts are exact and depend only on (preset, seed, scene, size).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from tea.core.types import GROUND_CATEGORIES, SCENES


@dataclass(frozen=True)
class Preset:
    name: str
    episodes_per_scene: int
    ground_counts: dict[str, tuple[int, ...]]  # per scene, in GROUND_CATEGORIES order, at episodes_per_scene
    subtask_counts: dict[int, int]  # per scene, subtask count -> episodes, at episodes_per_scene


PRESETS: dict[str, Preset] = {
    "a2a": Preset(
        name="a2a",
        episodes_per_scene=260,
        #                paved  dirt  meadow  sparse
        ground_counts={
            "farm": (15, 51, 58, 136),
            "greenhouse": (219, 19, 0, 22),
            "forest": (0, 59, 104, 97),
            "mountain": (15, 51, 59, 135),
            "garden": (106, 4, 150, 0),
            "village": (222, 19, 19, 0),
        },  # totals 577 / 203 / 390 / 390 = 0.37 / 0.13 / 0.25 / 0.25 of 1,560
        subtask_counts={2: 134, 3: 57, 4: 46, 5: 23},  # 804 low (51.5 %), 756 high
    ),
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown split preset {name!r}; known: {sorted(PRESETS)}") from None


def scaled_counts(counts: tuple[int, ...], total: int, size: int) -> list[int]:
    """``counts`` (summing to ``total``) rescaled to sum to ``size``: largest remainder, ties to the first."""
    exact = np.asarray(counts, float) * size / total
    out = np.floor(exact).astype(int)
    rest = size - int(out.sum())
    order = np.argsort(-(exact - out), kind="stable")
    out[order[:rest]] += 1
    return [int(v) for v in out]


@functools.lru_cache(maxsize=64)
def scene_assignment(name: str, seed: int, scene: str, episodes_per_scene: int) -> tuple[tuple[int, str], ...]:
    """(subtask count, ground) of episodes 1..episodes_per_scene of ``scene`` under preset ``name``."""
    p = get_preset(name)
    grounds = scaled_counts(p.ground_counts[scene], p.episodes_per_scene, episodes_per_scene)
    subs = scaled_counts(tuple(p.subtask_counts.values()), p.episodes_per_scene, episodes_per_scene)
    g_list = np.repeat(np.arange(len(GROUND_CATEGORIES)), grounds)
    s_list = np.repeat(np.array(list(p.subtask_counts)), subs)
    # entropy of length 4, so it never equals an episode's own SeedSequence([seed, scene, n])
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), SCENES.index(scene), 0, 2]))
    g_list = rng.permutation(g_list)
    s_list = rng.permutation(s_list)
    return tuple((int(s), GROUND_CATEGORIES[int(g)]) for s, g in zip(s_list, g_list))
