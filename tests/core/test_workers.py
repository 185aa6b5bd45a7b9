"""tea.core.workers.WorkerPool: jobs in spawned worker processes, a dead worker failing only the job that kills it
(whatever the load: the pool knows which job each worker runs), Ctrl-C left to the parent."""

import os
import signal
import threading
import time

import numpy as np
import pytest

from tea.runtime.tea_executor import ExecutionConfig, TEAExecutor
from tea.core.workers import PoolError, WorkerPool


def echo(x, delay=0.0):  # a job: (result, cpu seconds)
    time.sleep(delay)
    return (x, os.getpid()), 0.001


def boom(msg):
    raise ValueError(msg)


def die():
    os._exit(3)


def rendezvous(me, other, wait_s=60.0):
    """A job that only ends once ``other`` has started too (files as the meeting point): two of them finish only
    when two workers are alive at once, whatever the scheduling."""
    from pathlib import Path

    Path(me).touch()
    end = time.monotonic() + wait_s
    while not Path(other).exists():
        if time.monotonic() > end:
            raise TimeoutError(f"{other} never started: only one live worker")
        time.sleep(0.01)
    return os.getpid(), 0.0


def sigint_handler():
    return signal.getsignal(signal.SIGINT) == signal.SIG_IGN, 0.0


@pytest.fixture
def pool():
    p = WorkerPool(2)
    yield p
    p.close()


def test_concurrent_threads_get_their_own_replies(pool):
    out: dict = {}

    def worker(t):
        jobs = [(i, pool.submit(echo, (t, i), 0.002 * (i % 3))) for i in range(15)]
        for i, j in reversed(jobs):  # waited for in another order than sent
            out[(t, i)] = j.result()[0]

    threads = [threading.Thread(target=worker, args=(t,)) for t in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert out == {(t, i): (t, i) for t in range(8) for i in range(15)}
    assert pool.stats["jobs"] == 120 and pool.stats["cpu_s"] == pytest.approx(0.12)
    jobs = [pool.submit(echo, k, 0.05) for k in range(8)]  # outstanding at once: spread over both workers
    pids = {j.result()[1] for j in jobs}
    assert len(pids) == 2 and os.getpid() not in pids


def test_workers_start_on_the_first_job_and_zero_means_disabled():
    p = WorkerPool(0)
    assert not p.enabled and p.pids() == []
    with pytest.raises(PoolError, match="disabled"):
        p.submit(echo, 1)
    q = WorkerPool(1)
    try:
        assert q.enabled and q.pids() == []  # nothing started before a job
        assert q.submit(echo, 1).result()[0] == 1 and len(q.pids()) == 1
    finally:
        q.close()


def test_a_failing_job_raises_its_error_and_the_pool_goes_on(pool):
    with pytest.raises(ValueError, match="bad input"):
        pool.submit(boom, "bad input").result()
    assert pool.submit(echo, 1).result()[0] == 1


def test_an_unpicklable_job_fails_alone(pool):
    with pytest.raises(Exception):
        pool.submit(echo, lambda: 0).result(10)  # a lambda cannot go to another process
    assert pool.submit(echo, 1).result()[0] == 1


def test_a_dead_worker_fails_only_the_job_that_kills_it(pool, tmp_path):
    """Issue 28: with ProcessPoolExecutor a death broke every job in the executor; under load the innocent ones
    failed with it. Killers among innocents, queued and running: exactly the killers fail, each alone."""
    jobs = []
    for k in range(12):
        jobs.append(("die", pool.submit(die)) if k % 4 == 1 else (k, pool.submit(echo, k, 0.05 * (k % 3))))
    for k, j in jobs:
        if k == "die":
            with pytest.raises(PoolError, match="died running die"):
                j.result(60)
        else:
            assert j.result(60)[0] == k  # never a casualty of another job's death
    assert pool.stats["deaths"] == 3 and pool.stats["jobs"] == 9
    a, b = tmp_path / "a", tmp_path / "b"  # two live workers again: these two only end when both run at once
    pair = [pool.submit(rendezvous, str(a), str(b)), pool.submit(rendezvous, str(b), str(a))]
    pids = {j.result(90) for j in pair}
    assert len(pids) == 2 and set(pool.pids()) == pids


def test_a_worker_killed_between_jobs_is_replaced_and_no_job_fails(pool):
    import signal as sig

    pool.submit(echo, 0).result(60)
    killed = pool.pids()
    for pid in killed:
        os.kill(pid, sig.SIGKILL)
    end = time.monotonic() + 60
    while set(pool.pids()) & set(killed) and time.monotonic() < end:  # until the pool sees them gone
        time.sleep(0.01)
    assert [pool.submit(echo, k).result(60)[0] for k in range(4)] == list(range(4))
    assert not set(pool.pids()) & set(killed)


def gate(started, release, x, wait_s=120.0):
    """A job that says it started (a file) and runs until ``release`` exists: it is running for as long as a test
    needs, whatever the load."""
    from pathlib import Path

    Path(started).touch()
    end = time.monotonic() + wait_s
    while not Path(release).exists():
        if time.monotonic() > end:
            raise TimeoutError("never released")
        time.sleep(0.01)
    return (x, os.getpid()), 0.0


def _wait_for(path, limit_s=120.0):  # a bound on a hung test only, never a speed assumption
    end = time.monotonic() + limit_s
    while not path.exists():
        assert time.monotonic() < end, f"{path} never appeared"
        time.sleep(0.01)


def test_close_cancels_queued_jobs_and_a_closed_pool_restarts(tmp_path):
    """close() fails the queued jobs at once and waits for the running one (no clock: the running job ends only
    when the test releases it, after the queued ones have failed)."""
    p = WorkerPool(1)
    started, release = tmp_path / "started", tmp_path / "release"
    first = p.submit(gate, str(started), str(release), 0)
    queued = [p.submit(echo, k) for k in range(1, 8)]
    _wait_for(started)  # the one worker runs the first job; the other seven wait in the queue
    closer = threading.Thread(target=p.close)
    closer.start()
    for j in queued:  # failed while the first job still runs: close() does not wait for the queue
        with pytest.raises(PoolError, match="closed"):
            j.result(120)
    assert not first.done() and closer.is_alive()  # ... but it waits for what runs
    release.touch()
    closer.join(120)
    assert not closer.is_alive() and first.result()[0] == 0
    assert p.submit(echo, 2).result(120)[0] == 2  # a closed pool starts fresh workers
    p.close()


def test_ctrl_c_is_the_parents_a_worker_ignores_sigint(pool, tmp_path):
    assert pool.submit(sigint_handler).result() is True
    started, release = tmp_path / "started", tmp_path / "release"
    j = pool.submit(gate, str(started), str(release), "x")
    _wait_for(started)  # the job runs in a worker when Ctrl-C arrives
    for pid in pool.pids():  # as a terminal's Ctrl-C reaches the whole process group
        os.kill(pid, signal.SIGINT)
    release.touch()
    assert j.result(120)[0] == "x"


def test_a_segmenter_that_kills_its_worker_fails_that_frame_only():
    """BrokenProcessPool becomes that step's (so that episode's) error; the next frame is segmented as usual."""
    from tea.method.tea_module import TEAConfig, TEAModule
    from tea.core.types import Frame
    from tea.vlm.standins.scripted import ScriptedChatModel

    model = ScriptedChatModel(fn=lambda m: "<traversable_seg>1</traversable_seg><non-traversable_seg></non-traversable_seg>")
    tea = TEAExecutor(KillerSegmenter(), model, TEAConfig(), cache=False, execution=ExecutionConfig(pool_workers=1))
    try:
        with pytest.raises(PoolError, match="died"):
            tea.estimate(Frame.from_array(np.full((40, 60, 3), 255, np.uint8)))
        est = tea.estimate(Frame.from_array(np.zeros((40, 60, 3), np.uint8)))
        assert len(est.tmap.segments) == 1 and est.tmap.segments[0].area == 40 * 60
    finally:
        tea.close()


class KillerSegmenter:
    """A poolable segmenter whose worker dies on a white frame."""

    name = "killer"
    poolable = True

    def segment(self, image):
        from tea.core.types import Segment

        if image.min() == 255:
            os._exit(9)
        return [Segment(np.ones(image.shape[:2], bool))]

    def config_key(self):
        return "killer"


CTRL_C_SCRIPT = r'''
import os, signal, time
from tea.core.workers import PoolError, WorkerPool
from tests.core.test_workers import echo

if __name__ == "__main__":
    pool = WorkerPool(2)
    futs = [pool.submit(echo, k, 0.2) for k in range(40)]  # ~4 s of queued work
    futs[0].result()
    print("pids", *pool.pids(), flush=True)
    try:
        os.killpg(os.getpgid(0), signal.SIGINT)  # a terminal's Ctrl-C: the whole process group
        time.sleep(30)
    except KeyboardInterrupt:
        pool.close()
        failed = sum(1 for f in futs if isinstance(f.exception(), PoolError))
        print("cancelled", failed, flush=True)
'''


def test_ctrl_c_stops_cleanly_the_queue_is_cancelled_and_no_worker_is_left(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    script = tmp_path / "ctrl_c.py"
    script.write_text(CTRL_C_SCRIPT)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    # SIGINT back to its default: a suite started in the background (nohup, `&`) passes it on ignored
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60, env=env,
                       start_new_session=True, cwd=root,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert p.returncode == 0, p.stderr
    lines = dict(line.split(" ", 1) for line in p.stdout.splitlines())
    # the queue was dropped, not run (not how long close took: that is the box's speed, not the pool's behaviour)
    assert int(lines["cancelled"]) > 20
    for pid in map(int, lines["pids"].split()):
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # every worker has exited (and was reaped)
