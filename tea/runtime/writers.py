"""Writer threads: work a step hands off (evidence images, GT metrics, figures) runs here, off the step's path."""

from __future__ import annotations

import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor


class Writer:
    """A few writer threads and a bounded queue (a producer blocks when ``max_pending`` jobs wait, so memory stays
    flat). ``join(futures)`` waits for an episode's jobs and re-raises the first failure, so an episode folder is
    renamed into place only once everything it should hold is on disk."""

    def __init__(self, threads: int = 2, max_pending: int = 64):
        self.threads = max(0, int(threads))
        self._pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="tea-writer") if self.threads else None
        self._slots = threading.BoundedSemaphore(max(1, int(max_pending)))
        self._lock = threading.Lock()
        self.stats = {"jobs": 0, "cpu_s": 0.0}  # the jobs' own thread CPU (benchmarks report it apart)

    def _timed(self, fn, *args):
        t0 = time.thread_time()
        try:
            return fn(*args)
        finally:
            with self._lock:
                self.stats["jobs"] += 1
                self.stats["cpu_s"] += time.thread_time() - t0

    def submit(self, fn, *args) -> Future:
        if self._pool is None:  # writer_threads=0: inline
            f: Future = Future()
            try:
                f.set_result(self._timed(fn, *args))
            except BaseException as e:
                f.set_exception(e)
            return f
        self._slots.acquire()
        try:
            f = self._pool.submit(self._timed, fn, *args)
        except BaseException:
            self._slots.release()
            raise
        f.add_done_callback(lambda _: self._slots.release())
        return f

    @staticmethod
    def join(futures: list[Future]) -> None:
        for f in futures:
            f.result()

    @staticmethod
    def settle(futures: list[Future]) -> None:
        """Wait for jobs whatever their outcome (an episode that stopped early, before its folder goes)."""
        for f in futures:
            try:
                f.result()
            except Exception:
                pass

    def close(self, wait: bool = True) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=wait, cancel_futures=not wait)
