"""A process pool for the CPU work of a TEA step that would otherwise hold the main process: CPU segmentation
(the superpixel segmenter) and drawing + encoding the overlays O_i for a remote classifier.

With many episodes in flight against a server, the main process should only move bytes; these jobs are pure
functions of (frame bytes, masks, settings), so they run in worker processes (``tea.pool_workers``; 0 = off, all
in-process as before). Results are the same bytes the main process would make (the same functions run there). Each
job returns its own CPU time, summed in ``DrawPool.stats`` so benchmarks can report the pool apart.

Not a ``ProcessPoolExecutor``: its manager and feeder threads cost ~1.4 ms of the main process's CPU per TEA step
(four thread hand-offs per job, measured); here the submitting thread writes the job and the waiting thread reads
the reply.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np


def _frame_array(frame: Any) -> np.ndarray:
    if isinstance(frame, (bytes, bytearray)):
        import cv2

        img = cv2.imdecode(np.frombuffer(frame, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise OSError("draw pool: the frame bytes do not decode")
        return img
    return frame


def overlay_job(frame: Any, packed: np.ndarray, shape: tuple[int, int], c_u, alpha: float, fmt: str,
                quality: int, as_data_url: bool = False) -> tuple[list, float]:
    """(frame bytes or array, kept masks bit-packed (m, ceil(h*w/8)) or as segment-cache streams (a list of bytes,
    ``tea.segment.base.stream_mask``)) -> (encoded O_1..O_m' as bytes, or their data URLs' ASCII bytes with ``as_data_url``,
    CPU seconds). One blend of the frame serves every overlay (``tint_all``)."""
    from tea.segment.base import stream_mask
    from tea.tea_module import draw_overlay, tint_all
    from tea.types import data_url_ascii, encode_array

    t0 = time.process_time()
    img = _frame_array(frame)
    blended = tint_all(img, tuple(c_u), alpha)
    h, w = shape
    out: list = []
    for i in range(len(packed)):
        if isinstance(packed[i], (bytes, bytearray)):
            mask = stream_mask(packed[i], (h, w))
        else:
            mask = np.unpackbits(packed[i], count=h * w).reshape(h, w)  # 0/1 bytes: a mask for cv2 as is
        data = encode_array(draw_overlay(img, blended, mask, i + 1), fmt, quality)
        out.append(data_url_ascii(data, fmt) if as_data_url else data)
    return out, time.process_time() - t0


def segment_job(segmenter: Any, frame: Any) -> tuple[bytes, float]:
    """(picklable segmenter, frame bytes or array) -> (packed segments as the segment cache stores them, CPU s)."""
    from tea.segment.base import pack_segments

    t0 = time.process_time()
    segs = segmenter.segment(_frame_array(frame))
    return pack_segments(segs), time.process_time() - t0


class PoolError(RuntimeError):
    """A draw-pool job could not run: its worker process exited, or the pool was closed."""


class _Job:
    """A submitted job; ``result()`` waits for it (reading the worker's replies itself when no other thread is)."""

    __slots__ = ("worker", "done", "ok", "value")

    def __init__(self, worker: "_Worker"):
        self.worker, self.done, self.ok, self.value = worker, False, False, None

    def result(self) -> Any:
        if not self.done:
            self.worker.wait(self)
        if self.ok:
            return self.value
        raise self.value


def _worker_main(conn) -> None:
    """A worker process: (job id, fn, args) in, (job id, ok, (result, cpu s) or exception) out, until None or EOF."""
    import pickle
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it closes the pool
    while True:
        try:
            msg = conn.recv_bytes()
        except (EOFError, OSError):
            return
        item = pickle.loads(msg)
        if item is None:
            return
        jid, fn, args = item
        try:
            out = (jid, True, fn(*args))
        except BaseException as e:  # sent back: the job fails, not the worker
            out = (jid, False, e)
        try:
            data = pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as e:
            data = pickle.dumps((jid, False, PoolError(f"job result could not be sent: {e!r}")))
        try:
            conn.send_bytes(data)
        except (EOFError, OSError):
            return


class _Worker:
    """One worker process and its connection. Jobs go out from the submitting thread; replies are read by a thread
    waiting for one (the first to wait reads, handing each reply to its job; later waiters sleep until theirs is in
    or the reading turn is free): no manager or feeder threads, so a job costs one write, one read and at most one
    wake-up of the thread that waits for it."""

    def __init__(self, ctx, pool: "DrawPool"):
        parent, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True, name="tea-draw")
        self.proc.start()
        child.close()
        self.conn, self.pool = parent, pool
        self.cond = threading.Condition(threading.Lock())
        self.send_lock = threading.Lock()
        self.pending: dict[int, _Job] = {}
        self.reading = False
        self.dead: BaseException | None = None
        self.next_id = 0

    def submit(self, fn, args) -> _Job:
        import pickle

        job = _Job(self)
        with self.cond:
            if self.dead is not None:
                raise PoolError(f"draw pool worker is gone ({self.dead})")
            jid = self.next_id
            self.next_id += 1
        data = pickle.dumps((jid, fn, args), protocol=pickle.HIGHEST_PROTOCOL)  # may raise: nothing registered yet
        with self.cond:
            self.pending[jid] = job
        try:
            with self.send_lock:
                self.conn.send_bytes(data)
        except (OSError, EOFError) as e:
            self.fail(PoolError(f"draw pool worker is gone ({type(e).__name__}: {e})"))
        return job

    def outstanding(self) -> int:
        return len(self.pending)

    def fail(self, exc: BaseException) -> None:
        with self.cond:
            if self.dead is None:
                self.dead = exc
            for job in self.pending.values():
                job.ok, job.value, job.done = False, exc, True
            self.pending.clear()
            self.cond.notify_all()

    def wait(self, job: _Job) -> None:
        import pickle

        with self.cond:
            while not job.done and self.reading:
                self.cond.wait()
            if job.done:
                return
            self.reading = True  # this thread's turn to read replies
        try:
            while True:
                try:
                    jid, ok, value = pickle.loads(self.conn.recv_bytes())
                except (EOFError, OSError) as e:
                    self.fail(PoolError(f"draw pool worker exited ({type(e).__name__})"))
                    return
                if ok:
                    value, cpu = value
                    self.pool._count(cpu)
                with self.cond:
                    j = self.pending.pop(jid, None)
                    if j is not None:
                        j.ok, j.value, j.done = ok, value, True
                    if j is job:
                        return
                    self.cond.notify_all()  # someone else's reply
        finally:
            with self.cond:
                self.reading = False
                self.cond.notify_all()  # the next waiter takes the reading turn

    def close(self, timeout: float = 5.0) -> None:
        import pickle

        try:
            with self.send_lock:
                self.conn.send_bytes(pickle.dumps(None))
        except (OSError, EOFError):
            pass
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout)
        self.fail(PoolError("the draw pool was closed"))
        self.conn.close()


class DrawPool:
    """``workers`` spawned processes (spawn: safe next to the run's threads), started on first use. A job goes to the
    worker with the fewest outstanding jobs; a worker that exited fails its outstanding jobs and is replaced."""

    def __init__(self, workers: int):
        self.workers = max(0, int(workers))
        self._procs: list[_Worker] = []
        self._lock = threading.Lock()
        self.stats = {"jobs": 0, "cpu_s": 0.0}

    @property
    def enabled(self) -> bool:
        return self.workers > 0

    def _pick(self) -> _Worker:
        from multiprocessing import get_context

        with self._lock:
            ctx = get_context("spawn")
            if not self._procs:
                self._procs = [_Worker(ctx, self) for _ in range(self.workers)]
            for i, w in enumerate(self._procs):
                if w.dead is not None:  # replace it (its jobs have failed)
                    w.close(timeout=0.5)
                    self._procs[i] = _Worker(ctx, self)
            return min(self._procs, key=_Worker.outstanding)

    def _count(self, cpu: float) -> None:
        with self._lock:
            self.stats["jobs"] += 1
            self.stats["cpu_s"] += cpu

    def submit(self, fn, *args) -> _Job:
        """Run ``fn(*args) -> (result, cpu_s)`` in a worker; the job's ``result()`` gives ``result`` (or raises what
        the job raised, or ``PoolError``)."""
        return self._pick().submit(fn, args)

    def close(self) -> None:
        with self._lock:
            procs, self._procs = self._procs, []
        for w in procs:
            w.close()

    def __getstate__(self):
        raise TypeError("a DrawPool is not sent to other processes")
