"""Worker processes for the CPU work of a TEA step that would otherwise hold the main process: CPU segmentation (the
superpixel segmenter) and drawing + encoding the overlays O_i and the map O for a remote classifier
(``tea.pool_workers``; 0 = everything in-process). The jobs are pure functions (``tea.method.draw``), so the bytes are
the same either way; each returns its CPU time, summed in ``stats``. Processes, not threads: the superpixel
segmenter's region merging is Python, and in threads every job's CPU would be the main process's.

Not ``concurrent.futures.ProcessPoolExecutor`` (nor loky): when one of its workers dies, every job in it fails with
``BrokenProcessPool`` and it cannot say which job killed the worker. Here each worker process (spawn context: safe
beside the run's threads) is driven by one thread of the parent over its own pipe, one job at a time, so the job a
dead worker was running is known exactly: that job alone fails (``PoolError``), the thread starts a fresh process,
and every other job runs as if nothing happened; a job that kills its worker every time fails once, alone.
"""

from __future__ import annotations

import collections
import contextlib
import multiprocessing
import multiprocessing.connection
import signal
import threading
from concurrent.futures import Future
from typing import Any, Callable


class PoolError(RuntimeError):
    """A worker job could not run: its worker process died, or the pool was closed."""


def _name(fn: Any) -> str:
    return getattr(fn, "__name__", None) or repr(fn)[:80]


def _worker_main(conn) -> None:
    """A worker process: ``(fn, args)`` in, ``(True, fn(*args))`` or ``(False, exception)`` out; ``None`` ends it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops the run and closes the pool
    while True:
        try:
            msg = conn.recv()
        except EOFError:  # the parent went away
            return
        except BaseException as e:  # noqa: BLE001 - a job that cannot be unpickled here is that job's error
            conn.send((False, PoolError(f"the job could not be loaded in the worker: {type(e).__name__}: {e}")))
            continue
        if msg is None:
            return
        fn, args = msg
        try:
            out = (True, fn(*args))
        except BaseException as e:  # noqa: BLE001 - the job's error goes back to its caller
            out = (False, e)
        try:
            conn.send(out)
        except Exception as e:  # noqa: BLE001 - a result or error that cannot be pickled
            conn.send((False, PoolError(f"{_name(fn)}: its result could not be sent back ({type(e).__name__}: {e})")))


class _Worker:
    """One worker process and its end of the pipe, (re)started by the thread that drives it."""

    def __init__(self, ctx):
        self._ctx = ctx
        self.process = None
        self.conn = None

    def alive(self) -> bool:
        return self.process is not None and self.process.is_alive()

    def start(self) -> None:
        parent, child = self._ctx.Pipe()
        # daemonic: ended at the parent's exit whatever was left open; a daemonic parent (a launcher's worker) may not
        # have daemonic children, and there a worker ends when the pipe closes
        daemon = not multiprocessing.current_process().daemon
        p = self._ctx.Process(target=_worker_main, args=(child,), name="tea-pool-worker", daemon=daemon)
        p.start()
        child.close()
        self.process, self.conn = p, parent

    def reap(self) -> int | None:
        """Forget a dead process (joined: no zombie); its exit code."""
        p, self.process = self.process, None
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        if p is None:
            return None
        p.join(5)
        return p.exitcode

    def stop(self) -> None:
        if self.alive():
            with contextlib.suppress(OSError, ValueError):
                self.conn.send(None)
            self.process.join(10)
            if self.process.is_alive():
                self.process.terminate()
        self.reap()


class WorkerPool:
    """``workers`` spawned processes (0: disabled), started on the first job. ``submit(fn, *args)`` runs
    ``fn(*args) -> (result, cpu_s)`` in one and gives a ``Future`` of ``result``.

    A worker that dies fails only the job it was running (``PoolError`` naming the job: that episode's error); its
    thread starts a fresh process for the next job. ``stats``: jobs done, their CPU seconds, workers lost."""

    def __init__(self, workers: int):
        self.workers = max(0, int(workers))
        self.stats = {"jobs": 0, "cpu_s": 0.0, "deaths": 0}
        self._cond = threading.Condition()
        self._queue: collections.deque = collections.deque()  # (future, fn, args)
        self._threads: list[threading.Thread] = []
        self._workers: list[_Worker] = []
        self._stopping: threading.Event | None = None  # the running set's stop flag (a closed set keeps its own)

    @property
    def enabled(self) -> bool:
        return self.workers > 0

    def pids(self) -> list[int]:
        """The process ids of the live workers."""
        with self._cond:
            workers = list(self._workers)
        return [w.process.pid for w in workers if w.alive()]

    def _ensure_started(self) -> None:  # with self._cond held
        if self._threads:
            return
        ctx = multiprocessing.get_context("spawn")
        stop = self._stopping = threading.Event()
        self._workers = [_Worker(ctx) for _ in range(self.workers)]
        self._threads = [threading.Thread(target=self._drive, args=(w, stop), name=f"tea-pool-{k}", daemon=True)
                         for k, w in enumerate(self._workers)]
        for t in self._threads:
            t.start()

    def submit(self, fn: Callable[..., tuple[Any, float]], *args) -> Future:
        if not self.enabled:
            raise PoolError("the worker pool is disabled (workers=0)")
        out: Future = Future()
        with self._cond:
            self._ensure_started()
            self._queue.append((out, fn, args))
            self._cond.notify()
        return out

    def _drive(self, worker: _Worker, stop: threading.Event) -> None:
        """One worker's thread: take a job, run it in the process, replace the process when it dies."""
        try:
            with contextlib.suppress(Exception):  # retried (and reported) when a job needs it
                worker.start()  # at once: the first jobs do not wait for a spawn each
            while True:
                with self._cond:
                    while not self._queue and not stop.is_set():
                        self._cond.wait()
                    if stop.is_set():
                        return
                    fut, fn, args = self._queue.popleft()
                if fut.set_running_or_notify_cancel():
                    self._run(worker, fut, fn, args)
        finally:
            worker.stop()

    def _run(self, worker: _Worker, fut: Future, fn, args) -> None:
        if not worker.alive():
            if worker.process is not None:  # died between jobs (killed from outside): not this job's doing
                self._reap(worker)
            try:
                worker.start()
            except Exception as e:  # noqa: BLE001 - no process to run it in
                fut.set_exception(PoolError(f"a worker process could not start: {type(e).__name__}: {e}"))
                return
        try:
            worker.conn.send((fn, args))
        except (OSError, ValueError) as e:  # the pipe broke: the process is gone
            code = self._reap(worker)
            fut.set_exception(PoolError(f"a worker process died before running {_name(fn)} (exit code {code}): {e}"))
            return
        except Exception as e:  # noqa: BLE001 - the job cannot be pickled: its error, the worker is untouched
            fut.set_exception(e)
            return
        ready = multiprocessing.connection.wait([worker.conn, worker.process.sentinel])
        msg = None
        if worker.conn in ready:
            try:
                msg = worker.conn.recv()
            except (EOFError, OSError):
                msg = None
            except Exception as e:  # noqa: BLE001 - a reply that does not unpickle here
                fut.set_exception(PoolError(f"{_name(fn)}: its result could not be read ({type(e).__name__}: {e})"))
                return
        if msg is None:
            code = self._reap(worker)
            fut.set_exception(PoolError(f"a worker process died running {_name(fn)} (exit code {code})"))
            return
        ok, value = msg
        if not ok:
            fut.set_exception(value)
            return
        result, cpu = value
        with self._cond:
            self.stats["jobs"] += 1
            self.stats["cpu_s"] += cpu
        fut.set_result(result)

    def _reap(self, worker: _Worker) -> int | None:
        """Forget a dead worker process (counted in ``stats["deaths"]``); its exit code."""
        with self._cond:
            self.stats["deaths"] += 1
        return worker.reap()

    def close(self) -> None:
        """Stop the workers: queued jobs fail with ``PoolError``, running ones finish. The pool stays usable: a
        later job starts fresh workers."""
        with self._cond:
            threads, self._threads = self._threads, []
            queued = list(self._queue)
            self._queue.clear()
            if self._stopping is not None:
                self._stopping.set()
            self._cond.notify_all()
        for fut, _, _ in queued:
            if fut.set_running_or_notify_cancel():
                fut.set_exception(PoolError("the worker pool was closed"))
        for t in threads:
            t.join()
