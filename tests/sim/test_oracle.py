"""The closed-loop oracle replays the labelled motion and reaches the goal."""

import math

import numpy as np
import pytest

from tea.sim.oracle import MotionReplayOracle, closed_loop_agent, motion_schedule
from tea.core.types import LabelSpan

F, L, R, S, W = "[FORWARD]", "[LEFT ROTATE]", "[RIGHT ROTATE]", "[STOP]", "[WAIT]"


def test_schedule_drops_wait_and_rounds_durations():
    labels = [LabelSpan(0, 1.3, W), LabelSpan(1.3, 2.35, F), LabelSpan(2.35, 3.0, L), LabelSpan(3.0, 3.5, F),
              LabelSpan(3.5, 999, S)]
    # FORWARD 1.05 s -> 5 steps (round half up), LEFT 0.65 s -> 3, FORWARD 0.5 s -> 3
    assert motion_schedule(labels) == [F] * 5 + [L] * 3 + [F] * 3


def test_rotation_error_is_carried():
    # two left turns of 0.3 s each: 2 steps (0.4 s, +0.1 owed) then 1 step (0.2 s): 0.6 s in total
    labels = [LabelSpan(0, 0.3, L), LabelSpan(0.3, 1.0, F), LabelSpan(1.0, 1.3, L), LabelSpan(1.3, 999, S)]
    sched = motion_schedule(labels)
    assert sched.count(L) == 3
    # a right turn after a left overshoot turns a little more
    labels = [LabelSpan(0, 0.3, L), LabelSpan(0.3, 1.0, F), LabelSpan(1.0, 1.3, R), LabelSpan(1.3, 999, S)]
    assert motion_schedule(labels).count(R) == 2


def _replay(traj, schedule):
    x, y, h = traj.pose_at(0.0)
    for a in schedule:
        if a == F:
            x, y = x + traj.speed * 0.2 * math.cos(h), y + traj.speed * 0.2 * math.sin(h)
        elif a == L:
            h += traj.omega * 0.2
        elif a == R:
            h -= traj.omega * 0.2
    return x, y, h


@pytest.mark.parametrize("seed", range(4))
def test_replay_reaches_the_goal_on_many_generated_paths(seed):
    """Kinematics only (no rendering): 100 generator trajectories per seed, every one ends within 2 m."""
    from tea.data.synth.trajectory import plan_trajectory

    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(100):
        traj = plan_trajectory(rng, int(rng.integers(2, 6)))
        x, y, h = _replay(traj, motion_schedule(traj.labels))
        gx, gy, gh = traj.stop_pose
        worst = max(worst, math.hypot(x - gx, y - gy))
        assert abs((h - gh + math.pi) % (2 * math.pi) - math.pi) <= traj.omega * 0.1 + 1e-9  # half a step
    assert worst < 1.0


def test_oracle_agent_is_swapped_in_closed_loop_only():
    from tea.method.agent import FixedAgent, OracleAgent

    assert isinstance(closed_loop_agent(OracleAgent()), MotionReplayOracle)
    fixed = FixedAgent()
    assert closed_loop_agent(fixed) is fixed
