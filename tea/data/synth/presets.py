"""Split presets: a benchmark's size and its mix of scenes, ground categories and subtask counts.

``a2a`` is A2A's shape (the paper, /work/shared/paper/TEA-AgriVLN.tex): 1,560 episodes, 260 in each of the six
scenes. The paper gives no count table for the other two breakdowns, so the mix is derived from its tables
(docs/performance.md, "The a2a preset", shows the working):
- subtask counts: table 1's "all" column is the episode-weighted mean of its "low" (2 subtasks) and "high" (>= 3)
  columns, so each row gives the low share; the NE columns (two decimals on values of 0.3-7 m) give 0.50-0.52 in
  every row: 51.5 % low, i.e. 134 of each scene's 260 (assumed equal across scenes: the paper is silent). The
  split of the high part into 3 / 4 / 5 subtasks is not stated: the generator's own 0.25 : 0.20 : 0.10.
- ground categories: table 4's four per-category SR / NE of both methods, weighted by the category shares, must give
  table 1's overall SR / NE of both methods (4 equations, shares summing to 1): the non-negative least-squares
  solution is paved road 0.37, dirt 0.13, meadow 0.25, sparse plant 0.25 (it reproduces all four overall figures
  within 0.003). Per scene the paper says only that villages and greenhouses are mostly paved and mountains
  mostly dirt, meadow and sparse plant; the per-scene table below is the generator's own scene mix
  (``vocab.SCENE_GROUND_MIX``, which says the same) scaled by iterative proportional fitting to those totals.

Within a scene, episode ``n`` gets the ``n``-th entry of a seeded shuffle of the scene's ground list and,
independently, of its subtask-count list, so the counts are exact and the assignment depends only on
(preset, seed, scene, size): never on workers or generation order.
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
    description: str = ""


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
        description="A2A's size and mix: 1,560 episodes, 260 per scene",
    ),
}

for _p in PRESETS.values():
    assert set(_p.ground_counts) == set(SCENES)
    assert all(sum(v) == _p.episodes_per_scene and len(v) == len(GROUND_CATEGORIES) for v in _p.ground_counts.values())
    assert sum(_p.subtask_counts.values()) == _p.episodes_per_scene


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
