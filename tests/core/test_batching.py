"""The dynamic-batching scheduler: nothing lost or mixed under concurrent callers, groups kept apart, max_wait
respected, errors to the right callers, clean shutdown."""

import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tea.core.batching import EPISODES, BatchScheduler, InFlight


class Recorder:
    """A batch function that answers each item with a function of it and records the batches it saw."""

    def __init__(self, key=None, sleep=0.0):
        self.batches = []
        self.key = key
        self.sleep = sleep
        self.lock = threading.Lock()

    def __call__(self, items):
        with self.lock:
            self.batches.append(list(items))
        if self.sleep:
            time.sleep(self.sleep)
        return [("reply", it) for it in items]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(batch_size=st.integers(1, 8), wait_ms=st.sampled_from([0.0, 0.5, 2.0, 5.0]), threads=st.integers(1, 8),
       per_thread=st.integers(1, 6), groups=st.integers(1, 3), use_expected=st.booleans())
def test_never_loses_or_mixes_replies(batch_size, wait_ms, threads, per_thread, groups, use_expected):
    rec = Recorder()
    sched = BatchScheduler(rec, batch_size=batch_size, max_wait_ms=wait_ms, key=lambda it: it[1] % groups,
                           expected=(lambda: threads) if use_expected else None)

    def caller(t):
        got = []
        for j in range(per_thread):
            item = (t, t * 1000 + j)  # a request id unique to this caller and call
            got.append((item, sched(item)))
        return got

    with ThreadPoolExecutor(threads) as pool:
        results = [r for rs in pool.map(caller, range(threads)) for r in rs]
    sched.close()
    assert all(reply == ("reply", item) for item, reply in results)  # each caller got its own reply
    seen = [it for b in rec.batches for it in b]
    assert sorted(seen) == sorted(item for item, _ in results)  # every request exactly once
    assert len(seen) == threads * per_thread
    for b in rec.batches:
        assert 1 <= len(b) <= batch_size
        assert len({it[1] % groups for it in b}) == 1  # one group (generation settings) per batch
    assert sched.stats.items == len(seen) and sched.stats.batches == len(rec.batches)


def test_full_batch_goes_at_once_and_groups_are_separate():
    rec = Recorder()
    sched = BatchScheduler(rec, batch_size=4, max_wait_ms=60_000, key=lambda it: it % 2)
    t0 = time.monotonic()
    futs = [sched.submit(i) for i in (0, 2, 4, 6)]  # one full group: no waiting for the minute
    assert [f.result(timeout=10) for f in futs] == [("reply", i) for i in (0, 2, 4, 6)]
    assert time.monotonic() - t0 < 10 and sched.stats.flush["full"] == 1
    odd = sched.submit(1)  # a lone item of the other group waits for companions until close()
    time.sleep(0.05)
    assert not odd.done()
    sched.close()
    assert odd.result(timeout=5) == ("reply", 1) and sched.stats.flush["close"] == 1
    with pytest.raises(RuntimeError, match="closed"):
        sched.submit(3)


def test_max_wait_is_respected():
    rec = Recorder()
    sched = BatchScheduler(rec, batch_size=8, max_wait_ms=80)
    t0 = time.monotonic()
    assert sched(7) == ("reply", 7)
    waited = time.monotonic() - t0
    assert waited >= 0.08  # it did wait for companions ...
    assert waited < 3.0  # ... but not much longer than max_wait (generous bound: a shared, noisy CPU)
    assert sched.stats.flush == {"wait": 1} and rec.batches == [[7]]
    # items queued together within max_wait share one batch
    futs = [sched.submit(i) for i in range(3)]
    assert [f.result(timeout=5) for f in futs] == [("reply", i) for i in range(3)]
    assert rec.batches[-1] == [0, 1, 2]
    sched.close()


def test_no_waiting_when_every_caller_is_waiting():
    rec = Recorder()
    n = InFlight()
    sched = BatchScheduler(rec, batch_size=8, max_wait_ms=60_000, expected=n)
    with n.track():
        assert n() == 1
        t0 = time.monotonic()
        assert sched("x") == ("reply", "x")  # the only caller in flight: no one can join, so no minute's wait
        assert time.monotonic() - t0 < 10 and sched.stats.flush == {"all_waiting": 1}
    assert n() == 0
    sched.close()


def test_errors_go_to_the_callers_of_that_batch_only():
    def fn(items):
        if any(it == "bad" for it in items):
            raise ValueError("broken batch")
        return [it.upper() for it in items]

    sched = BatchScheduler(fn, batch_size=4, max_wait_ms=50, key=lambda it: it == "bad")
    with ThreadPoolExecutor(4) as pool:
        futs = {it: pool.submit(sched, it) for it in ("a", "bad", "b", "c")}
        for it, f in futs.items():
            if it == "bad":
                with pytest.raises(ValueError, match="broken batch"):
                    f.result(timeout=10)
            else:
                assert f.result(timeout=10) == it.upper()
    assert sched("d") == "D"  # the worker survived the error
    assert sched.stats.errors == 1
    sched.close()


def test_wrong_result_count_is_an_error_for_the_batch():
    sched = BatchScheduler(lambda items: items[:-1], batch_size=2, max_wait_ms=0)
    with pytest.raises(RuntimeError, match="returned 0 results for 1 items"):
        sched(1)
    sched.close()


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="batch_size"):
        BatchScheduler(lambda x: x, batch_size=0)
    with pytest.raises(ValueError, match="max_wait_ms"):
        BatchScheduler(lambda x: x, max_wait_ms=-1)


def test_daemon_worker_does_not_hold_up_exit():
    code = ("from tea.core.batching import BatchScheduler\n"
            "s = BatchScheduler(lambda xs: xs, batch_size=4, max_wait_ms=10)\n"
            "assert s(1) == 1\n"
            "f = s.submit(2)  # left queued, never closed\n"
            "print('done')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "done", r.stderr


def test_episodes_counter_is_shared():
    before = EPISODES()
    with EPISODES.track(), EPISODES.track():
        assert EPISODES() == before + 2
    assert EPISODES() == before


def test_idle_worker_ends_and_frees_the_model():
    import gc
    import weakref

    class Model:
        def run(self, items):
            return items

    def workers():
        return [t for t in threading.enumerate() if t.name == "idle-test-scheduler"]

    def until_no_worker():  # a condition, not a duration: a loaded box only takes longer
        deadline = time.monotonic() + 30
        while workers() and time.monotonic() < deadline:
            time.sleep(0.02)
        return not workers()

    model = Model()
    ref = weakref.ref(model)
    sched = BatchScheduler(model.run, batch_size=2, max_wait_ms=0, idle_exit_s=0.05, name="idle-test")
    assert sched(1) == 1
    assert until_no_worker()  # no thread left behind by an idle scheduler
    assert sched(2) == 2  # the next submit starts a new worker
    assert until_no_worker()
    del sched, model
    gc.collect()
    assert ref() is None  # nothing keeps the model alive once its scheduler is gone
