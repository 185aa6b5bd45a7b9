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

import os
import struct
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


def pool_masks(segments: list) -> Any:
    """What a job gets for the masks of ``segments``: the segment-cache entries' compressed streams when they all
    have them (a few hundred bytes each), else the masks bit-packed (m, ceil(h*w/8))."""
    if all(hasattr(s, "stream") for s in segments):
        return [s.stream for s in segments]
    return np.stack([s.packed_bits() for s in segments])


def _mask(packed: Any, i: int, shape: tuple[int, int]) -> np.ndarray:
    from tea.segment.base import stream_mask

    h, w = shape
    if isinstance(packed[i], (bytes, bytearray)):
        return stream_mask(packed[i], (h, w))
    return np.unpackbits(packed[i], count=h * w).reshape(h, w)  # 0/1 bytes: a mask for cv2 as is


def overlay_job(frame: Any, packed: np.ndarray, shape: tuple[int, int], c_u, alpha: float, fmt: str,
                quality: int, as_data_url: bool = False) -> tuple[list, float]:
    """(frame bytes or array, kept masks as ``pool_masks`` gives them) -> (encoded O_1..O_m' as bytes, or their
    data URLs' ASCII bytes with ``as_data_url``, CPU seconds). One blend of the frame serves every overlay
    (``tint_all``)."""
    from tea.tea_module import draw_overlay, tint_all
    from tea.types import data_url_ascii, encode_array

    t0 = time.process_time()
    img = _frame_array(frame)
    blended = tint_all(img, tuple(c_u), alpha)
    out: list = []
    for i in range(len(packed)):
        data = encode_array(draw_overlay(img, blended, _mask(packed, i, shape), i + 1), fmt, quality)
        out.append(data_url_ascii(data, fmt) if as_data_url else data)
    return out, time.process_time() - t0


def map_job(frame: Any, packed: Any, shape: tuple[int, int], positive: list[int], negative: list[int], c_plus,
            c_minus, alpha: float, zone: tuple[float, float, float] | None, fmt: str, quality: int
            ) -> tuple[bytes, float]:
    """The traversability map O of a frame (``tea.tea_module.traversability_image``, the zone drawn when ``zone``
    is (t_z, b_z, h_z)) -> (its data URL's ASCII bytes, CPU seconds). Only the masks of G+ and G- are inflated."""
    from tea.tea_module import draw_zone, traversability_image
    from tea.types import Segment, data_url_ascii, encode_array

    t0 = time.process_time()
    img = _frame_array(frame)
    used = set(positive) | set(negative)
    blank = np.zeros(shape, bool)  # segments in neither list are never read: one shared stand-in
    segs = [Segment(_mask(packed, i, shape).view(bool) if i + 1 in used else blank) for i in range(len(packed))]
    out = traversability_image(img, segs, positive, negative, tuple(c_plus), tuple(c_minus), alpha)
    if zone is not None:
        out = draw_zone(out, *zone)
    return data_url_ascii(encode_array(out, fmt, quality), fmt), time.process_time() - t0


def segment_job(segmenter: Any, frame: Any) -> tuple[bytes, float]:
    """(picklable segmenter, frame bytes or array) -> (packed segments as the segment cache stores them, CPU s)."""
    from tea.segment.base import pack_segments

    t0 = time.process_time()
    segs = segmenter.segment(_frame_array(frame))
    return pack_segments(segs), time.process_time() - t0


def _read_exact(fd: int, n: int) -> bytearray:
    buf = bytearray(n)
    view, pos = memoryview(buf), 0
    while pos < n:
        got = os.readv(fd, [view[pos:]])
        if got == 0:
            raise EOFError("draw pool connection closed")
        pos += got
    return buf


def read_message(fd: int) -> bytearray:
    """One message as ``multiprocessing.Connection.send_bytes`` frames it (a big-endian int32 length, -1 then a
    uint64 for 2 GiB or more), read straight into one buffer of its size: ``recv_bytes`` reads into fresh buffers,
    a BytesIO and a copy of that (several copies of a ~300 kB reply of overlay data URLs per classification)."""
    (n,) = struct.unpack("!i", _read_exact(fd, 4))
    if n == -1:
        (n,) = struct.unpack("!Q", _read_exact(fd, 8))
    return _read_exact(fd, n)


class Deferred:
    """A pool job submitted on the first ``result()`` (then shared by every caller): nothing is drawn for a result
    nobody asks for (a reply-cache hit never reads the images), and every job in a worker has a thread waiting for
    it, so its replies are always read. (Jobs submitted early and never read would fill the connection: the worker
    blocks sending a reply nobody reads, and the next submitter blocks sending it a job.)"""

    __slots__ = ("pool", "fn", "args", "job", "lock")

    def __init__(self, pool: "DrawPool", fn, *args):
        self.pool, self.fn, self.args, self.job = pool, fn, args, None
        self.lock = threading.Lock()

    def result(self) -> Any:
        with self.lock:
            if self.job is None:
                self.job = self.pool.submit(self.fn, *self.args)
                self.args = ()  # the frame bytes and masks are in the worker now
        return self.job.result()


class PoolError(RuntimeError):
    """A draw-pool job could not run: its worker process exited, or the pool was closed."""


class _Job:
    """A submitted job; ``result()`` waits for it (reading the worker's replies itself when no other thread is).
    ``wake`` is held until the job's owner is to wake: its reply is in, or the reading turn is passed to it."""

    __slots__ = ("worker", "done", "ok", "value", "wake", "waiters")

    def __init__(self, worker: "_Worker"):
        self.worker, self.done, self.ok, self.value, self.waiters = worker, False, False, None, 0
        self.wake = threading.Lock()  # released once per wake-up, only while someone waits (see _Worker.wait)
        self.wake.acquire()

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
    waiting for one (the first to wait reads, handing each reply to its job and waking only that job's owner; when
    its own is in, it passes the reading turn to one other waiter): no manager or feeder threads, and each wake-up
    is of the one thread it concerns, so a job costs one write, one read and at most one wake-up of its waiter.
    """

    def __init__(self, ctx, pool: "DrawPool"):
        parent, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True, name="tea-draw")
        self.proc.start()
        child.close()
        self.conn, self.pool = parent, pool
        self.lock = threading.Lock()
        self.send_lock = threading.Lock()
        self.pending: dict[int, _Job] = {}
        self.reading = False
        self.closing = False  # close() was called while a thread was reading: that thread closes the connection
        self.dead: BaseException | None = None
        self.next_id = 0

    def submit(self, fn, args) -> _Job:
        import pickle

        job = _Job(self)
        with self.lock:
            if self.dead is not None:
                raise PoolError(f"draw pool worker is gone ({self.dead})")
            jid = self.next_id
            self.next_id += 1
        data = pickle.dumps((jid, fn, args), protocol=pickle.HIGHEST_PROTOCOL)  # may raise: nothing registered yet
        with self.lock:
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
        with self.lock:
            if self.dead is None:
                self.dead = exc
            for job in self.pending.values():
                job.ok, job.value, job.done = False, exc, True
                if job.waiters:
                    job.wake.release()  # its waiters pass the wake-up on to each other
            self.pending.clear()

    def wait(self, job: _Job) -> None:
        """Until ``job`` is done. Several threads may wait for one job: a woken waiter that finds it done passes the
        wake-up on to the next (each release of ``wake`` is matched by one waiter's acquire)."""
        import pickle

        with self.lock:
            if job.done:
                return
            lead = not self.reading
            if lead:
                self.reading = True  # this thread's turn to read replies
            else:
                job.waiters += 1
        if not lead:
            job.wake.acquire()  # the reply is in, or the reading turn is ours
            with self.lock:
                job.waiters -= 1
                if job.done:
                    if job.waiters:
                        job.wake.release()
                    return
        try:
            while True:
                try:
                    jid, ok, value = pickle.loads(read_message(self.conn.fileno()))
                except (EOFError, OSError) as e:
                    self.fail(PoolError(f"draw pool worker exited ({type(e).__name__})"))
                    return
                if ok:
                    value, cpu = value
                    self.pool._count(cpu)
                with self.lock:
                    j = self.pending.pop(jid, None)
                    if j is not None:
                        j.ok, j.value, j.done = ok, value, True
                        if j.waiters:
                            j.wake.release()  # wake that job's waiters only (this one's too, if others wait for it)
                        if j is job:
                            return
        finally:
            with self.lock:  # pass the reading turn to a waiter whose reply is not in yet, else free it
                nxt = next((j for j in self.pending.values() if j.waiters), None)
                if nxt is not None:
                    nxt.wake.release()
                else:
                    self.reading = False
                    if self.closing:
                        self.conn.close()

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
        with self.lock:
            # a thread reading replies reads on the connection's fd until EOF (the worker is gone): closing it under
            # that thread could let a file opened meanwhile take the fd number and be read as replies
            if self.reading:
                self.closing = True
            else:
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
