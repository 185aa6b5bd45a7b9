"""Worker processes for the CPU work of a TEA step that would otherwise hold the main process: CPU segmentation (the
superpixel segmenter) and drawing + encoding the overlays O_i and the map O for a remote classifier
(``tea.pool_workers``; 0 = everything in-process). The jobs are pure functions (``tea.method.draw``), so the bytes are the
same either way.

A ``concurrent.futures.ProcessPoolExecutor`` with the spawn context (safe beside the run's threads), started on the
first job. Processes, not threads: OpenCV releases the GIL while it blends and encodes, but the superpixel
segmenter's region merging is Python, and in threads every job's CPU is the main process's (measured, 2 workers:
~1 ms of main-process CPU per job in processes against ~11 ms per overlay job and ~49 ms per segmentation in
threads, for about the same wall time). Each job returns its CPU time, summed in ``stats``.
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable


class PoolError(RuntimeError):
    """A worker job could not run: its worker process died, or the pool was closed."""


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops the run and closes the pool


class WorkerPool:
    """``workers`` spawned processes (0: disabled). ``submit(fn, *args)`` runs ``fn(*args) -> (result, cpu_s)``
    in one and gives a ``Future`` of ``result``.

    A worker that dies breaks the whole executor (``BrokenProcessPool`` for every job in it): the pool starts a fresh
    one and runs each of those jobs once more there, so only a job that breaks its worker again fails (with
    ``PoolError``: that episode's error), not the other episodes' jobs."""

    def __init__(self, workers: int):
        self.workers = max(0, int(workers))
        self.stats = {"jobs": 0, "cpu_s": 0.0}
        self._executor: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    @property
    def enabled(self) -> bool:
        return self.workers > 0

    def _current(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._executor is None:
                self._executor = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                                     initializer=_ignore_sigint)
            return self._executor

    def _drop(self, ex: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._executor is ex:
                self._executor = None
        ex.shutdown(wait=False)  # it is broken; may run in its own manager thread, so no waiting

    def submit(self, fn: Callable[..., tuple[Any, float]], *args) -> Future:
        out: Future = Future()
        self._start(out, fn, args, tries=2)
        return out

    def _start(self, out: Future, fn, args, tries: int) -> None:
        ex = self._current()
        try:
            inner = ex.submit(fn, *args)
        except BrokenProcessPool:
            self._drop(ex)
            if tries > 1:
                return self._start(out, fn, args, tries - 1)
            out.set_exception(PoolError("a worker process died"))
            return
        except RuntimeError as e:  # shut down under us (close() from another thread)
            out.set_exception(PoolError(f"the worker pool was closed ({e})"))
            return
        inner.add_done_callback(lambda f: self._finish(f, ex, out, fn, args, tries))

    def _finish(self, f: Future, ex: ProcessPoolExecutor, out: Future, fn, args, tries: int) -> None:
        if f.cancelled():
            out.set_exception(PoolError("the worker pool was closed"))
            return
        exc = f.exception()
        if isinstance(exc, BrokenProcessPool):
            self._drop(ex)
            if tries > 1:
                self._start(out, fn, args, tries - 1)
            else:
                out.set_exception(PoolError(f"a worker process died running {getattr(fn, '__name__', fn)}"))
        elif exc is not None:
            out.set_exception(exc)
        else:
            result, cpu = f.result()
            with self._lock:
                self.stats["jobs"] += 1
                self.stats["cpu_s"] += cpu
            out.set_result(result)

    def close(self) -> None:
        """Stop the workers: queued jobs are cancelled (their futures fail with ``PoolError``), running ones
        finish. The pool stays usable: a later job starts fresh workers."""
        with self._lock:
            ex, self._executor = self._executor, None
        if ex is not None:
            ex.shutdown(wait=True, cancel_futures=True)

    def __getstate__(self):
        raise TypeError("a WorkerPool is not sent to other processes")
