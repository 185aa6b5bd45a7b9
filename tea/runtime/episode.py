"""One episode: its frame source, the agent's steps with the callbacks' hooks, its files and its atomic commit."""

from __future__ import annotations

import errno
import logging

from tea.core.batching import EPISODES
from tea.score.protocol import evaluate_episode
from tea.runtime.loop import RecordedFrames, run_episode
from tea.eval.results import subtask_count
from tea.runtime.context import CallbackError, CallbackList, EpisodeContext, RunContext
from tea.runtime.run_folder import RunFolder, storage_error
from tea.runtime.writers import Writer
from tea.sim.run_files import write_closed_loop
from tea.sim.simulator import Simulator, SimulatorFrames

log = logging.getLogger("tea")
WRITE_FAULTS = (errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class Cancelled(Exception):
    """Raised inside a worker between steps once the run is stopping."""


def execute(episode, index: int, *, agent, protocol, run: RunContext, folder: RunFolder, callbacks: CallbackList,
            writer: Writer, sim_cfg=None, live: dict | None = None) -> dict:
    """Run and write one episode; returns its row. A step's masks and images are dropped once its callbacks have
    had them, so memory stays flat however long the episode."""
    loop_cfg = (run.cfg.get("loop") if hasattr(run.cfg, "get") else None) or {}
    horizon, states_at = str(loop_cfg.get("horizon", "released")), str(loop_cfg.get("states_logged_at", "same_tick"))
    # the recorded frames, or the simulator of the episode's world: a broken one fails here, before any folder exists
    frames = RecordedFrames(episode, horizon) if sim_cfg is None else \
        SimulatorFrames(Simulator.from_episode(episode, sim_cfg))
    ep = EpisodeContext(episode, index, folder.temp(episode.episode_id), frames, _submit=writer.submit)
    stop, committed, ended = run.stop, False, False
    live = {} if live is None else live  # the runner's view of running episodes (a stop waits for those writing)
    live[episode.episode_id] = ep

    def on_step(_loop, rec):
        if stop.is_set():
            raise Cancelled(episode.episode_id)
        ep.steps += 1
        callbacks.call("on_step", run, ep, rec, episode=ep)
        rec.tea_result = None  # the run's record keeps no masks: a callback that wants them took a copy

    try:
        callbacks.call("on_episode_start", run, ep, episode=ep)
        with EPISODES.track():  # local models' batching schedulers count the episodes in flight
            ep.run = loop = run_episode(agent, episode, protocol, run.mode, on_step=on_step, frames=frames,
                                        horizon=horizon, states_at=states_at)
        ep.phase = "writing"
        Writer.join(ep.jobs)  # the steps' jobs (evidence, GT counts) are done before the episode is summed up
        folder.write_run_files(ep.folder, loop)
        n_sub = len(loop.subtasks) if loop.subtasks else None
        if sim_cfg is not None:
            res = write_closed_loop(ep.folder, episode, loop, frames.sim, n_sub)
        else:
            res = evaluate_episode(episode, loop.predictions, loop.states_log, n_sub, protocol)
        extra = {"calls": loop.calls, "steps": len(loop.records), "wall_s": round(loop.wall_s, 3), "error": loop.error,
                 "scene": episode.scene, "ground": episode.ground, "n_subtasks": subtask_count(episode, ep.folder),
                 "speculative_discarded": loop.state.speculative_discarded if loop.state else 0}
        ep.result = {**res.to_json(), **extra}
        ended = True
        callbacks.call("on_episode_end", run, ep, episode=ep)
        Writer.join(ep.jobs)
        folder.commit(ep.folder, episode.episode_id, res, extra)
        committed = True
        if loop.error:
            log.warning("%s: %s (scored as the protocol scores an episode without predictions)", episode.episode_id,
                        loop.error)
        return ep.result
    except BaseException as e:
        if not ended:  # every started episode ends: the callbacks see why it did not finish
            ep.result, ep.error = None, f"{type(e).__name__}: {e}"
            if not isinstance(e, CallbackError):
                callbacks.call("on_episode_end", run, ep, episode=ep)
        if isinstance(e, OSError) and e.errno in WRITE_FAULTS:  # the disk, not the episode: the run stops
            raise storage_error(e, ep.folder) from None
        raise
    finally:
        Writer.settle(ep.jobs)  # an episode that stopped early: its jobs finish before its folder goes
        if not committed:
            folder.drop(ep.folder)
        live.pop(episode.episode_id, None)
