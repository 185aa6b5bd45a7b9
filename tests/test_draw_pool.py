"""tea.draw_pool.DrawPool: jobs in worker processes, replies read by the waiting threads (no manager thread)."""

import os
import threading
import time

import pytest

from tea.draw_pool import DrawPool, PoolError


def echo(x, delay=0.0):  # a job: (result, cpu seconds)
    time.sleep(delay)
    return (x, os.getpid()), 0.001


def boom(msg):
    raise ValueError(msg)


def die():
    os._exit(3)


@pytest.fixture
def pool():
    p = DrawPool(2)
    yield p
    p.close()


def test_concurrent_threads_get_their_own_replies(pool):
    out: dict[int, object] = {}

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


def test_a_failing_job_raises_its_error_and_the_pool_goes_on(pool):
    with pytest.raises(ValueError, match="bad input"):
        pool.submit(boom, "bad input").result()
    assert pool.submit(echo, 1).result()[0] == 1


def test_an_unpicklable_job_fails_at_submit_and_leaves_nothing_outstanding(pool):
    with pytest.raises(Exception):
        pool.submit(echo, lambda: 0)  # a lambda cannot go to another process
    assert pool.submit(echo, 1).result()[0] == 1
    assert all(w.outstanding() == 0 for w in pool._procs)


def test_a_dead_worker_fails_its_jobs_and_is_replaced(pool):
    slow = pool.submit(echo, "slow", 0.5)  # on one worker
    j = pool.submit(die)  # on the other
    with pytest.raises(PoolError, match="exited"):
        j.result()
    assert slow.result()[0] == "slow"  # the other worker's job is untouched
    jobs = [pool.submit(echo, k, 0.05) for k in range(6)]
    got = [x.result() for x in jobs]
    assert [g[0] for g in got] == list(range(6)) and len({g[1] for g in got}) == 2  # two live workers again


def test_close_fails_what_is_left_and_a_closed_pool_restarts(pool):
    j = pool.submit(echo, 1, 5.0)
    pool.close()
    with pytest.raises(PoolError):
        j.result()
    assert pool.submit(echo, 2).result()[0] == 2


def test_close_never_closes_the_connection_under_a_reading_thread(monkeypatch):
    """Ctrl-C closes the pool while an episode thread reads replies: that thread keeps its fd until it has read EOF
    (closed under it, the fd number could be reused by a file opened meanwhile and read as replies)."""
    import tea.draw_pool as dp

    real, reading, close_done, closed_seen = dp.read_message, threading.Event(), threading.Event(), []

    def watched(fd):
        reading.set()
        assert close_done.wait(10)  # close() has run to its end while this thread was "in" the read
        closed_seen.append(worker.conn.closed)
        return real(fd)

    monkeypatch.setattr(dp, "read_message", watched)
    p = DrawPool(1)
    job = p.submit(echo, "x", 0.5)
    worker = p._procs[0]
    errors = []

    def wait():
        try:
            job.result()
        except PoolError as e:
            errors.append(e)

    t = threading.Thread(target=wait)
    t.start()
    assert reading.wait(5)
    p.close()
    close_done.set()
    t.join(10)
    assert not t.is_alive() and len(errors) == 1  # the job failed with PoolError, the reader left
    assert closed_seen and not any(closed_seen)  # never read on a closed connection
    assert worker.conn.closed and not worker.reading  # and the reader closed it on leaving


def test_read_message_reads_what_send_bytes_sends_whole():
    """The pool's reader takes ``Connection.send_bytes`` messages straight into one buffer of their size."""
    import multiprocessing
    import threading

    from tea.draw_pool import read_message

    a, b = multiprocessing.Pipe(duplex=True)
    msgs = [b"", b"x", bytes(range(256)) * 300, bytes(1_000_003)]  # empty, tiny, > one socket buffer
    t = threading.Thread(target=lambda: [a.send_bytes(m) for m in msgs])
    t.start()
    got = [read_message(b.fileno()) for _ in msgs]
    t.join()
    assert [bytes(g) for g in got] == msgs and all(type(g) is bytearray for g in got)
    a.close()
    with pytest.raises(EOFError):
        read_message(b.fileno())


def test_several_threads_waiting_for_one_job_all_get_it():
    """Waiters of one job pass the wake-up on; a leader reading for another job wakes them."""
    p = DrawPool(1)
    try:
        first = p.submit(echo, "first", 0.3)  # the leader waits for this one
        shared = p.submit(echo, "shared", 0.1)  # three threads wait for this one
        got = []
        lead = threading.Thread(target=lambda: got.append(first.result()[0]))
        lead.start()
        time.sleep(0.05)
        waiters = [threading.Thread(target=lambda: got.append(shared.result()[0])) for _ in range(3)]
        for t in waiters:
            t.start()
        for t in [lead, *waiters]:
            t.join(10)
        assert not any(t.is_alive() for t in [lead, *waiters])
        assert sorted(got) == ["first"] + ["shared"] * 3
        assert p.submit(echo, "after", 0.0).result()[0] == "after"  # the reading turn was freed
    finally:
        p.close()


def test_deferred_jobs_run_only_when_asked_and_never_clog_the_workers():
    """A result nobody asks for is never submitted (a reply-cache hit reads no image), so no reply is left unread
    in a worker's connection: before, ~3 unread overlay replies filled it and the next submit blocked for good."""
    from tea.draw_pool import Deferred

    p = DrawPool(1)
    try:
        unread = [Deferred(p, echo, bytes(300_000)) for _ in range(50)]  # 15 MB that would never be read
        assert p.stats["jobs"] == 0 and not p._procs  # nothing sent: the pool has not even started
        for i in range(20):  # other jobs go through
            assert p.submit(echo, i).result()[0] == i
        d = Deferred(p, echo, "once", 0.2)
        out = []
        threads = [threading.Thread(target=lambda: out.append(d.result()[0])) for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        assert out == ["once"] * 3
        assert p.stats["jobs"] == 21 and len(unread) == 50  # one job for the three callers
    finally:
        p.close()
