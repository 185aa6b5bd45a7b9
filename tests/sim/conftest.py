"""A tiny synthetic split (written once per session) and simulator helpers."""

from __future__ import annotations

import math

import pytest


@pytest.fixture(scope="session")
def sim_split(synth_split):
    """The session's synthetic split (tests/conftest.py: the same two episodes, seed 3, farm and village), made
    once for the whole suite; no test writes into it (a test that breaks a world copies the split first)."""
    return synth_split


@pytest.fixture(scope="session")
def sim_episodes(sim_split):
    from tea.data.a2a import load_dataset

    return load_dataset(sim_split).episodes


@pytest.fixture(scope="session")
def scenes(sim_episodes):
    """episode id -> SyntheticScene (rebuilt once; tests that edit a world rebuild their own)."""
    from tea.sim.scene import load_scene

    return {ep.episode_id: load_scene(ep) for ep in sim_episodes}


def add_wall(scene, distance: float, thickness: float = 0.3, width: float = 3.0, height: float = 1.0):
    """A building-class wall across the start heading, its near face ``distance`` m ahead of the start pose."""
    from tea.data.synth.objects import box
    from tea.data.synth.world import Instance

    x, y, h = scene.start
    inst = max(scene.world.instances) + 1
    scene.world.instances[inst] = Instance(inst, "building", height)
    c = distance + thickness / 2
    scene.world.parts.append(box(inst, x + c * math.cos(h), y + c * math.sin(h), h, thickness, width, height, (90, 90, 90)))
    return inst
