"""TEA as a run executes it: the pure method (``tea.method.tea_module.TEAModule``) wrapped with disk caches and
worker processes. Results are the method's, byte for byte; only where and how often the work is done changes.

- Stage one's S(I) is cached on disk by (frame content, segmenter config): the segmenter's raw masks as COCO RLE,
  so the area filter runs after the cache and a tau_a sweep reuses the segmentation. With ``tea.pool_workers`` a
  poolable (CPU) segmenter runs in a worker process.
- Stage two's classification is cached by (frame, kept masks, classifier identity: model, sampling, prompts, R and
  every option that changes the request or its reading) when sampling is deterministic. With worker processes the
  overlays O_i a remote classifier needs are drawn and encoded there (data URLs made in the worker), and so is the
  map O of an alarm, for the rethink.
"""

from __future__ import annotations

import json
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass
from typing import Annotated, Any, Literal

from tea.core import masks
from tea.core.cache import DiskCache, key_of
from tea.core.digest import source_version
from tea.core.params import NEUTRAL, NONNEG, ONE_UP
from tea.core.types import LEFT, RIGHT, Frame, Segment
from tea.core.workers import WorkerPool
from tea.method import prompts
from tea.method.alarm import AlarmRule
from tea.method.draw import job_image, map_job, overlay_job, segment_job
from tea.method.tea_module import (
    PROMPT_NAMES,
    Classification,
    Estimate,
    TEAConfig,
    TEAModule,
    TEAResult,
)
from tea.segment.base import ENTRY_FORMAT, segments_from_entry, segments_to_entry
from tea.vlm.base import ChatModel, GenerationConfig
from tea.vlm.cache import model_identity

SPECULATIVE = ("adaptive", "always", "off")


# what writes and reads a segment-cache entry: part of its key, so an entry of other code is never read
ENTRY_CODE = (segments_to_entry, segments_from_entry, masks.to_json, masks.from_json)
SEGMENT_CACHE_VERSION = f"{ENTRY_FORMAT}:{source_version(*ENTRY_CODE)}"


@dataclass(frozen=True)
class ExecutionConfig:
    """How a run executes TEA, never what it computes: the config's ``tea`` section holds these beside the method's
    ``TEAConfig`` fields. Results are identical whatever the values."""

    # classify as soon as the frame arrives, concurrently with the decision (the classification does not depend on
    # it); a rotation discards it. adaptive: unless the previous decision was a rotation | always | off. YAML's
    # true / false read as always / off.
    speculative: Annotated[Literal[SPECULATIVE] | bool, NEUTRAL] = "adaptive"
    # worker processes for CPU segmentation and for drawing + encoding the overlays of a remote classifier
    # (tea.core.workers); 0: everything in-process
    pool_workers: Annotated[int, NONNEG, NEUTRAL] = 0
    # threads the speculative classifications run on (at most this many ahead of their decisions)
    speculative_threads: Annotated[int, ONE_UP, NEUTRAL] = 64

    def __post_init__(self):
        if isinstance(self.speculative, bool):
            object.__setattr__(self, "speculative", "always" if self.speculative else "off")


class _Speculative:
    """Stages one and two started when the frame arrived, in a thread, concurrently with the decision."""

    def __init__(self, future: Future):
        self.future = future

    def result(self) -> tuple[Estimate, float, float]:
        t0 = time.perf_counter()
        est, took, _ = self.future.result()  # raises what the classification raised, as the sequential order would
        return est, took, time.perf_counter() - t0

    def discard(self) -> bool:
        self.future.cancel()  # not started yet: no request is made; else it finishes unseen (its errors are not ours)
        return True


class _Item:
    """Element ``i`` of a future's list result, itself future-like (``result()``)."""

    __slots__ = ("future", "i")

    def __init__(self, future, i: int):
        self.future, self.i = future, i

    def result(self):
        return self.future.result()[self.i]


class TEAExecutor(TEAModule):
    """``TEAModule`` with the segment and classification caches under ``cache_dir`` (off with ``cache=False`` or
    no folder), run as ``execution`` says: ``pool_workers`` worker processes (0: in-process) and ``speculative``
    (``start``)."""

    def __init__(self, segmenter: Any, classifier: ChatModel, cfg: TEAConfig | None = None,
                 gen: GenerationConfig | None = None, cache_dir: str | None = None, cache: bool = True,
                 rule: AlarmRule | None = None, execution: ExecutionConfig | None = None):
        super().__init__(segmenter, classifier, cfg, gen, rule)
        self.execution = execution or ExecutionConfig()
        self.seg_cache = DiskCache(cache_dir, "segments", enabled=cache)
        self.cls_cache = DiskCache(cache_dir, "classifications", enabled=cache and self.gen.deterministic)
        self._cls_key: str | None = None
        self._lock = threading.Lock()
        self.stats = {"segment_cpu_s": 0.0, "segmentations": 0}  # the segmenter's own CPU (thread time), for benchmarks
        self.pool = WorkerPool(self.execution.pool_workers)  # its CPU: self.pool.stats
        self._threads: ThreadPoolExecutor | None = None

    def close(self) -> None:
        """Stop the worker processes (queued jobs cancelled); the module stays usable (workers restart on need)."""
        self.pool.close()

    # -- speculation: stages one and two started with the frame, concurrently with the decision
    def start(self, frame: Frame, previous_action: str | None = None):
        """``speculative``: always, adaptive (unless the previous decision was a rotation: rotations come in runs, so
        few classifications are wasted) or off (the method's order). The classification never sees the decision and
        the alarm is judged after both, so every decision and result is the one of the sequential order."""
        mode, rotating = self.execution.speculative, previous_action in (LEFT, RIGHT)
        if mode == "off" or (mode == "adaptive" and rotating):
            return super().start(frame, previous_action)
        with self._lock:
            if self._threads is None:
                self._threads = ThreadPoolExecutor(self.execution.speculative_threads, thread_name_prefix="tea-spec")
        return _Speculative(self._threads.submit(super().start(frame, previous_action).result))  # the method's, early

    # -- identities
    def _segmenter_key(self) -> str:
        key = getattr(self.segmenter, "config_key", None)
        return key() if callable(key) else type(self.segmenter).__name__

    def _classifier_key(self) -> str:
        if self._cls_key is None:  # fixed for the module's life: built once
            c, model = self.cfg, self.classifier
            area_size = list(c.camera_size) if c.frame_size == "camera" else None
            self._cls_key = json.dumps(
                {
                    "model": model_identity(model) if hasattr(model, "name") else type(model).__name__,
                    "gen": asdict(self.gen),
                    "prompts": prompts.digests(PROMPT_NAMES),
                    "R": c.robot_identity,
                    "c_u": c.c_u,
                    "alpha": c.alpha,
                    "tau_a": c.tau_a,
                    "unlisted": c.unlisted,
                    "in_both": c.in_both,
                    "filter": [c.filter_strict, c.filter_order, c.filter_iou, area_size],
                    "style": c.style.key(),
                    "message": [c.classifier_message, c.classifier_tags],
                },
                sort_keys=True,
            )
        return self._cls_key

    # -- stage one: S(I), cached, in a worker process when the segmenter allows
    def segment(self, frame: Frame) -> tuple[list[Segment], bool]:
        key = key_of("seg", SEGMENT_CACHE_VERSION, frame.digest, self._segmenter_key())
        entry = self.seg_cache.get_json(key)
        if entry is not None:
            try:
                return segments_from_entry(entry), True
            except ValueError:  # a foreign or damaged entry: recompute (and overwrite it)
                pass
        if self.pool.enabled and getattr(self.segmenter, "poolable", False):
            out = self.pool.submit(segment_job, self.segmenter, job_image(frame)).result()
            segs = [Segment(rle=r, score=sc, label=lb) for r, sc, lb in out]
        else:
            t0 = time.thread_time()
            segs, _ = super().segment(frame)
            with self._lock:
                self.stats["segment_cpu_s"] += time.thread_time() - t0
        with self._lock:
            self.stats["segmentations"] += 1
        if self.seg_cache.enabled:
            self.seg_cache.put_json(key, segments_to_entry(segs))
        return segs, False

    # -- stage two: the classification, cached; overlays drawn and encoded in a worker for a remote classifier
    def ask(self, frame: Frame, segments: list[Segment], overlays: list[Frame], masks_key: str
            ) -> tuple[Classification, str, bool]:
        key = key_of("cls", frame.digest, masks_key, self._classifier_key())
        hit = self.cls_cache.get_json(key)
        if hit is not None:
            return Classification(hit["thought"], hit["positive"], hit["negative"], hit["problems"],
                                  hit.get("attempts", 1)), hit["raw"], True
        c = self.cfg
        enc = getattr(self.classifier, "image_encoding", None)  # (format, quality) of a backend that sends bytes
        if enc and self.pool.enabled:  # draw and encode O_i in a worker process, in the format the request needs
            job = self.pool.submit(overlay_job, job_image(frame), [s.rle for s in segments], c.c_u, c.alpha,
                                   enc[0], enc[1], True, c.style)
            for i, o in enumerate(overlays):  # the worker sends data URLs: base64 made there, not here
                o.promise(enc[0], enc[1], _Item(job, i))
        cls, raw, _ = super().ask(frame, segments, overlays, masks_key)
        self.cls_cache.put_json(key, {"thought": cls.thought, "positive": cls.positive, "negative": cls.negative,
                                      "problems": cls.problems, "raw": raw, "attempts": cls.attempts})
        return cls, raw, False

    # -- stage three: an alarm's map O drawn and encoded in a worker for the rethink
    def promise_map(self, est: Estimate, fmt: str, quality: int) -> bool:
        """Have the map O of ``est`` drawn and encoded in a worker process for its data URL in (``fmt``, ``quality``)
        (the same bytes as drawing it here). False (nothing promised) without a pool, without segments, when the map
        has been drawn already or its data URL is made or promised."""
        c, tmap, m = self.cfg, est.tmap, est.map_image
        if not self.pool.enabled or not tmap.segments or est.frame is None or m.decoded or m.has_data_url(fmt, quality):
            return False
        zone = (c.t_z, c.b_z, c.h_z) if c.draw_zone_in_map else None
        job = self.pool.submit(map_job, job_image(est.frame), [s.rle for s in tmap.segments], list(tmap.positive),
                               list(tmap.negative), c.c_plus, c.c_minus, c.alpha, zone, fmt, quality, c.style)
        m.promise(fmt, quality, job)
        return True

    def judge(self, est: Estimate, action: str | None, map_encoding: tuple[str, int] | None = None,
              tick: int | None = None) -> TEAResult:
        res = super().judge(est, action, map_encoding, tick)
        if res.alarm and map_encoding:
            self.promise_map(est, *map_encoding)
        return res
