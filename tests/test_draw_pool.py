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
