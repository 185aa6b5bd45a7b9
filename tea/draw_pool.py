"""A process pool for the CPU work of a TEA step that would otherwise hold the main process: CPU segmentation
(the superpixel segmenter) and drawing + encoding the overlays O_i for a remote classifier.

With many episodes in flight against a server, the main process should only move bytes; these jobs are pure
functions of (frame bytes, masks, settings), so they run in worker processes (``tea.pool_workers``; 0 = off, all
in-process as before). Results are the same bytes the main process would make (the same functions run there). Each
job returns its own CPU time, summed in ``DrawPool.stats`` so benchmarks can report the pool apart.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import Future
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
    ``tea.segment.base.stream_mask``)) -> (encoded O_1..O_m' as bytes, or as data URL strings with ``as_data_url``,
    CPU seconds). One blend of the frame serves every overlay (``tint_all``)."""
    from tea.segment.base import stream_mask
    from tea.tea_module import draw_overlay, tint_all
    from tea.types import encode_array, make_data_url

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
        out.append(str(make_data_url(data, fmt)) if as_data_url else data)
    return out, time.process_time() - t0


def segment_job(segmenter: Any, frame: Any) -> tuple[bytes, float]:
    """(picklable segmenter, frame bytes or array) -> (packed segments as the segment cache stores them, CPU s)."""
    from tea.segment.base import pack_segments

    t0 = time.process_time()
    segs = segmenter.segment(_frame_array(frame))
    return pack_segments(segs), time.process_time() - t0


class DrawPool:
    """``workers`` spawned processes (spawn: safe next to the run's threads), started on first use."""

    def __init__(self, workers: int):
        self.workers = max(0, int(workers))
        self._pool = None
        self._lock = threading.Lock()
        self.stats = {"jobs": 0, "cpu_s": 0.0}

    @property
    def enabled(self) -> bool:
        return self.workers > 0

    def _executor(self):
        with self._lock:
            if self._pool is None:
                from concurrent.futures import ProcessPoolExecutor
                from multiprocessing import get_context

                self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"))
            return self._pool

    def _count(self, cpu: float) -> None:
        with self._lock:
            self.stats["jobs"] += 1
            self.stats["cpu_s"] += cpu

    def submit(self, fn, *args) -> Future:
        """Run ``fn(*args) -> (result, cpu_s)`` in the pool; the future gives ``result``."""
        inner = self._executor().submit(fn, *args)
        outer: Future = Future()

        def done(f: Future) -> None:
            try:
                res, cpu = f.result()
            except BaseException as e:
                outer.set_exception(e)
                return
            self._count(cpu)
            outer.set_result(res)

        inner.add_done_callback(done)
        return outer

    def close(self) -> None:
        with self._lock:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None

    def __getstate__(self):
        raise TypeError("a DrawPool is not sent to other processes")
