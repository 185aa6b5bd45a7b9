"""TEA, the Traversability Estimation Alarm (paper section "TEA Module", SPEC section 5).

Stage one: segment I, drop masks with area < tau_a*h*w, overlay each kept mask in c_u with its number (O_i).
Stage two: a VLM classifies every segment as traversable (G+) or not (G-) for robot R; the map O tints G+ in c+
and G- in c- on I. Stage three: S+ / S- are the shares of the trapezoidal alarming zone Z covered by the union of
G+ / G- masks, and a rule decides whether the decision-maker must rethink.

Stages one and two depend only on the frame (not on the agent) in the open-loop benchmark, so their results are
cached on disk by (frame content, segmenter config) and (frame, masks, classifier config).

Cost: the frame is hashed once (``Frame.digest``) for every key; overlays O_i and the map O are lazy ``Frame``s,
drawn only when a consumer needs their pixels or bytes (a classifier or reply-cache miss, a rethink, evidence),
with digests derived from what they are made of (frame digest, mask digest, colours), so no cache key hashes them.
Blends run through ``cv2.addWeighted`` on the mask's bounding box.
"""

from __future__ import annotations

import functools
import hashlib
import json
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from tea import prompts
from tea.cache import DiskCache, key_hasher, key_of
from tea.geometry import keep_by_area, zone_fraction, zone_mask, zone_polygon
from tea.parsing import first_tag, parse_number_list
from tea.types import Action, Frame, Segment, TraversabilityMap
from tea.vlm.base import ChatModel, GenerationConfig, Message

# Part of the derived digests of overlays and maps: bump it whenever their drawing changes, so reply caches keyed
# by those digests never serve a reply to differently drawn pixels.
DRAW_VERSION = 2

PROMPT_NAMES = ["classify_system", "classify_user", "classify_reminder"]
ALARM_RULES = ("bidirectional", "forward_only", "stop_only", "never")
UNLISTED_POLICIES = ("unknown", "non_traversable", "traversable")
BOTH_POLICIES = ("non_traversable", "traversable", "unknown")
SPECULATIVE = ("adaptive", "always", "off")

BGR = tuple[int, int, int]


@dataclass(frozen=True)
class TEAConfig:
    """Paper hyperparameters as defaults (colours in BGR, as the paper gives them)."""

    tau_a: float = 0.02
    c_u: BGR = (210, 210, 255)
    c_plus: BGR = (185, 225, 255)
    c_minus: BGR = (210, 210, 255)
    alpha: float = 0.5  # open: the paper does not give the blend factor of its overlays
    robot_identity: str = "This is a four-leg robotic dog."
    t_z: float = 0.32
    b_z: float = 0.4
    h_z: float = 0.1
    tau_plus: float = 0.5
    tau_minus: float = 0.1
    rule: str = "bidirectional"
    unlisted: str = "unknown"  # a kept segment in neither list: counts in neither S+ nor S-
    in_both: str = "non_traversable"  # a segment in both lists: the cautious reading
    draw_zone_in_map: bool = False  # the paper's map O has no zone outline; evidence images always draw it
    max_attempts: int = 2  # classifier calls when the reply has neither list tag
    # Execution, not method: classify as soon as the frame arrives, concurrently with the decision (the
    # classification does not depend on it); a rotation discards it. Results are identical either way.
    speculative: str = "adaptive"  # adaptive: unless the previous decision was a rotation | always | off
    # Worker processes for CPU segmentation and for drawing + encoding the overlays of a remote classifier
    # (tea.draw_pool); 0: everything in-process. Execution only: the bytes are the same.
    pool_workers: int = 0

    def __post_init__(self):  # values are checked by tea.config_schema (refinements of these fields)
        if isinstance(self.speculative, bool):  # yaml true/false
            object.__setattr__(self, "speculative", "always" if self.speculative else "off")


# ----------------------------------------------------------------------------- stage one


def filter_segments(segments: list[Segment], h: int, w: int, tau_a: float = 0.02) -> list[Segment]:
    """Drop noisy segments: keep area >= tau_a * h * w, in the segmenter's order."""
    keep = keep_by_area([s.area for s in segments], h, w, tau_a)
    return [segments[i] for i in keep]


# addWeighted rounds to nearest; this offset makes it truncate like the float formula it replaced
# (trunc((1 - alpha) * px + alpha * c)), so overlays, maps and every cached reply stay bit-identical. Exact for
# alpha = 0.5 (fractions .0/.5); other alphas can differ by 1 where the fraction is >= 0.999.
_TRUNC = -0.499


def tint(image: np.ndarray, mask: np.ndarray, color: BGR, alpha: float = 0.5) -> np.ndarray:
    """Blend ``color`` over the masked pixels of a copy of ``image``: trunc((1 - alpha) * px + alpha * color),
    by ``cv2.addWeighted`` on the mask's bounding box (no boolean fancy indexing of the whole frame)."""
    import cv2

    out = np.array(image, copy=True)
    m8 = np.ascontiguousarray(mask, dtype=bool).view(np.uint8)
    x, y, w, h = cv2.boundingRect(m8)
    if w == 0 or h == 0:
        return out
    roi = out[y : y + h, x : x + w]
    colour = solid(out.shape, color)[y : y + h, x : x + w]
    blended = cv2.addWeighted(roi, 1.0 - alpha, colour, alpha, _TRUNC)
    cv2.copyTo(blended, m8[y : y + h, x : x + w], roi)  # writes into the ROI view of ``out``
    return out


def tint_all(image: np.ndarray, color: BGR, alpha: float = 0.5) -> np.ndarray:
    """The whole frame blended with ``color`` as ``tint`` blends masked pixels: the m overlays of a frame share one
    blend and each only pastes its mask (``paste``), bit-identical to ``tint`` per mask."""
    import cv2

    return cv2.addWeighted(np.ascontiguousarray(image), 1.0 - alpha, solid(image.shape, color), alpha, _TRUNC)


@functools.lru_cache(maxsize=8)  # a run needs one per colour (c_u, c+, c-) and frame size
def _solid(shape: tuple[int, ...], color: BGR) -> np.ndarray:
    out = np.empty(shape, np.uint8)
    out[:] = np.asarray(color, dtype=np.uint8)
    out.flags.writeable = False  # shared by every caller
    return out


def solid(shape: tuple[int, ...], color) -> np.ndarray:
    """A read-only uint8 image of ``shape`` in one colour, made once per (shape, colour): filling a 640x360 frame
    by broadcasting costs ~1.5 ms, more than the blend it feeds (~0.1 ms)."""
    return _solid(tuple(int(v) for v in shape), tuple(int(v) for v in color))


def paste(image: np.ndarray, blended: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """A copy of ``image`` with ``blended``'s pixels where ``mask`` (bool, or 0/1 uint8) is set."""
    import cv2

    out = np.array(image, copy=True)
    m8 = mask.view(np.uint8) if mask.dtype == bool else mask
    cv2.copyTo(blended, np.ascontiguousarray(m8), out)
    return out


def draw_number(image: np.ndarray, n: int) -> np.ndarray:
    """The segment number in a white box in the top-left corner (in place, returns the image)."""
    import cv2

    label = str(n)
    scale, thick = 0.9, 2
    (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    x0, y0 = 4, 4
    cv2.rectangle(image, (x0, y0), (x0 + max(tw + 16, 44), y0 + th + base + 12), (255, 255, 255), -1)
    cv2.putText(image, label, (x0 + 8, y0 + th + 6), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick, cv2.LINE_AA)
    return image


def draw_overlay(image: np.ndarray, blended: np.ndarray, mask: np.ndarray, n: int) -> np.ndarray:
    """O_n: the mask's pixels from ``blended`` (``tint_all`` of the frame in c_u) on I, numbered n."""
    return draw_number(paste(image, blended, mask), n)


def segment_overlays(image: np.ndarray, segments: list[Segment], c_u: BGR, alpha: float = 0.5) -> list[np.ndarray]:
    """O_1..O_m': each mask tinted in c_u on I, numbered from 1 (one blend of I serves them all)."""
    blended = tint_all(image, c_u, alpha)
    return [draw_overlay(image, blended, s.mask, i) for i, s in enumerate(segments, start=1)]


# ----------------------------------------------------------------------------- stage two


def classifier_messages(image: "Frame | np.ndarray", overlays: list, robot_identity: str) -> list[Message]:
    """System prompt P_sys^C (the paper's wording) and user input P_usr^C(R, I, O_1..O_m')."""
    text = prompts.render("classify_user", robot_identity=robot_identity.strip(), n_segments=len(overlays))
    user: list = [text, image]
    for i, o in enumerate(overlays, start=1):
        user += [f"Segment {i}:", o]
    user.append("</images>")
    return [Message.text("system", prompts.load("classify_system")), Message("user", user)]


@dataclass
class Classification:
    thought: str
    positive: list[int]
    negative: list[int]
    problems: list[str] = field(default_factory=list)
    attempts: int = 0  # classifier calls it took (also when later served from the cache: logical calls)


def parse_classification(text: str, n: int, unlisted: str = "unknown", in_both: str = "non_traversable") -> Classification:
    """Extract rho_C, G+ and G- and make them a partition of 1..n where the reply is not one.

    Policy (the paper assumes a clean partition): numbers outside 1..n are dropped; duplicates within a list are
    merged; a number in both lists goes to ``in_both``; a number in neither goes to ``unlisted`` ("unknown" =
    in neither set, so it counts in neither S+ nor S-). Every repair is listed in ``problems``.
    """
    thought = first_tag(text, "thought_summary") or ""
    pos_raw, p1 = parse_number_list(first_tag(text, "traversable_seg"))
    neg_raw, p2 = parse_number_list(first_tag(text, "non-traversable_seg"))
    problems = [f"traversable_seg: {p}" for p in p1] + [f"non-traversable_seg: {p}" for p in p2]
    out_of_range = sorted({x for x in pos_raw + neg_raw if not 1 <= x <= n})
    if out_of_range:
        problems.append(f"numbers out of range 1..{n}: {out_of_range}")
    pos = {x for x in pos_raw if 1 <= x <= n}
    neg = {x for x in neg_raw if 1 <= x <= n}
    if len(pos) < len([x for x in pos_raw if 1 <= x <= n]) or len(neg) < len([x for x in neg_raw if 1 <= x <= n]):
        problems.append("duplicated numbers")
    both = pos & neg
    if both:
        problems.append(f"in both lists: {sorted(both)} -> {in_both}")
        pos -= both
        neg -= both
        if in_both == "traversable":
            pos |= both
        elif in_both == "non_traversable":
            neg |= both
    missing = set(range(1, n + 1)) - pos - neg - (both if in_both == "unknown" else set())
    if missing:
        problems.append(f"not listed: {sorted(missing)} -> {unlisted}")
        if unlisted == "traversable":
            pos |= missing
        elif unlisted == "non_traversable":
            neg |= missing
    return Classification(thought, sorted(pos), sorted(neg), problems)


def traversability_image(
    image: np.ndarray,
    segments: list[Segment],
    positive: list[int],
    negative: list[int],
    c_plus: BGR,
    c_minus: BGR,
    alpha: float = 0.5,
) -> np.ndarray:
    """The map O: G+ masks tinted c+, G- masks tinted c- (G- drawn last: where masks overlap, caution shows)."""
    h, w = image.shape[:2]
    pos = np.zeros((h, w), bool)
    neg = np.zeros((h, w), bool)
    for n in positive:
        pos |= segments[n - 1].mask
    for n in negative:
        neg |= segments[n - 1].mask
    return tint(tint(image, pos & ~neg, c_plus, alpha), neg, c_minus, alpha)


def draw_zone(image: "np.ndarray | Frame", t_z: float, b_z: float, h_z: float, color: BGR = (0, 200, 255)) -> np.ndarray:
    import cv2

    image = image.array if isinstance(image, Frame) else image
    h, w = image.shape[:2]
    poly = np.round(zone_polygon(h, w, t_z, b_z, h_z)).astype(np.int32)
    poly[:, 1] = np.minimum(poly[:, 1], h - 1)
    out = np.array(image, copy=True)
    cv2.polylines(out, [poly.reshape(-1, 1, 2)], True, color, 2, cv2.LINE_AA)
    return out


# ----------------------------------------------------------------------------- stage three


_ZONE_ROWS: dict[int, tuple[np.ndarray, tuple[int, int, int, np.ndarray]]] = {}


def _zone_rows(zone: np.ndarray) -> tuple[int, int, int, np.ndarray]:
    """(y0, y1, |Z|, Z's rows h-1..y0 bit-packed bottom-up) of a zone mask; made once per zone array
    (``tea.geometry.zone_mask`` hands out one read-only array per geometry)."""
    hit = _ZONE_ROWS.get(id(zone))
    if hit is not None and hit[0] is zone:
        return hit[1]
    ys = np.flatnonzero(zone.any(axis=1))
    if ys.size == 0:
        out = (0, 0, 0, np.zeros(0, np.uint8))
    else:
        y0 = int(ys[0])
        out = (y0, int(ys[-1]) + 1, int(np.count_nonzero(zone)), np.packbits(zone[y0:][::-1].ravel()))
    if not zone.flags.writeable:  # only arrays nobody can change are remembered (and kept alive by the memo)
        if len(_ZONE_ROWS) > 16:
            _ZONE_ROWS.clear()
        _ZONE_ROWS[id(zone)] = (zone, out)
    return out


def zone_scores(tmap: TraversabilityMap, zone: np.ndarray) -> tuple[float, float]:
    """S+ = |(∪ G+ masks) ∩ Z| / |Z| and S- likewise (a pixel in overlapping masks counts once per union)."""
    shape = zone.shape
    y0, y1, z_count, zbits = _zone_rows(zone)
    if z_count == 0:
        return 0.0, 0.0
    pos, neg = tmap.packed_union(tmap.positive, shape, y0), tmap.packed_union(tmap.negative, shape, y0)
    if pos is not None and neg is not None:
        # segment-cache entries not inflated yet: AND with the zone packed the same way, count (no mask rows unpacked)
        return int(np.bitwise_count(pos & zbits).sum()) / z_count, int(np.bitwise_count(neg & zbits).sum()) / z_count
    # Z is zero outside its rows, so the fractions over those rows are the fractions over the frame
    z = zone[y0:y1]
    return (
        zone_fraction(tmap.union(tmap.positive, shape, (y0, y1)), z),
        zone_fraction(tmap.union(tmap.negative, shape, (y0, y1)), z),
    )


def alarm(action: str | None, s_plus: float, s_minus: float, tau_plus: float = 0.5, tau_minus: float = 0.1,
          rule: str = "bidirectional") -> bool:
    """The rule-based alarm A(S+, S-) (paper equations for FORWARD and STOP; strict inequalities as written)."""
    if rule not in ALARM_RULES:
        raise ValueError(f"alarm rule must be one of {ALARM_RULES}, got {rule!r}")
    if rule == "never":
        return False
    if action == Action.FORWARD.value and rule in ("bidirectional", "forward_only"):
        return s_minus > tau_minus
    if action == Action.STOP.value and rule in ("bidirectional", "stop_only"):
        return s_plus > tau_plus and s_minus < tau_minus
    return False


# ----------------------------------------------------------------------------- the module


def _pool_image(frame: Frame):
    """What a worker process gets: the file's bytes when there are some (small; it decodes them), else pixels."""
    return frame.source if frame.source is not None and frame.source_format is not None else np.asarray(frame.array)


class _Item:
    """Element ``i`` of a future's list result, itself future-like (``result()``)."""

    __slots__ = ("future", "i")

    def __init__(self, future, i: int):
        self.future, self.i = future, i

    def result(self):
        return self.future.result()[self.i]


@dataclass
class Estimate:
    """Stages one and two for one frame (independent of the decision, so it can run while the decision is made)."""

    tmap: TraversabilityMap
    map_image: Frame  # lazy: drawn only for a rethink or evidence
    overlays: list[Frame]  # lazy O_i
    timings: dict[str, float]
    cached: dict[str, bool]
    calls: int
    frame: Frame | None = None  # the frame I (what a draw-pool job for the map needs)


@dataclass
class TEAResult:
    alarm: bool
    s_plus: float
    s_minus: float
    tmap: TraversabilityMap
    map_image: Frame  # what the decision-maker sees on a rethink (lazy: drawn on first use)
    overlays: list[Frame] | None  # O_i (lazy)
    timings: dict[str, float]
    cached: dict[str, bool]
    classifier_calls: int = 0


def _model_identity(model) -> str:
    from tea.vlm.cache import model_identity

    return model_identity(model) if hasattr(model, "name") else type(model).__name__


class TEAModule:
    def __init__(
        self,
        segmenter: Any,
        classifier: ChatModel,
        cfg: TEAConfig | None = None,
        gen: GenerationConfig | None = None,
        cache_dir: str | None = None,
        cache: bool = True,
    ):
        self.segmenter = segmenter
        self.classifier = classifier
        self.cfg = cfg or TEAConfig()
        self.gen = gen or GenerationConfig()
        self.seg_cache = DiskCache(cache_dir, "segments", enabled=cache)
        self.cls_cache = DiskCache(cache_dir, "classifications", enabled=cache and self.gen.deterministic)
        self._cls_key: str | None = None
        self._lock = threading.Lock()
        self.stats = {"segment_cpu_s": 0.0, "segmentations": 0}  # the segmenter's own CPU (thread time), for benchmarks
        from tea.draw_pool import DrawPool

        self.pool = DrawPool(self.cfg.pool_workers)  # its CPU: self.pool.stats

    # -- keys
    def _segmenter_key(self) -> str:
        key = getattr(self.segmenter, "config_key", None)
        return key() if callable(key) else type(self.segmenter).__name__

    def _classifier_key(self) -> str:
        if self._cls_key is None:  # fixed for the module's life: built once
            c = self.cfg
            self._cls_key = json.dumps(
                {
                    "model": _model_identity(self.classifier),
                    "gen": asdict(self.gen),
                    "prompts": prompts.digests(PROMPT_NAMES),
                    "R": c.robot_identity,
                    "c_u": c.c_u,
                    "alpha": c.alpha,
                    "tau_a": c.tau_a,
                    "unlisted": c.unlisted,
                    "in_both": c.in_both,
                },
                sort_keys=True,
            )
        return self._cls_key

    # -- stages one and two
    def segments(self, image: "Frame | np.ndarray", frame_key: str | None = None) -> tuple[list[Segment], bool]:
        segs, _, hit = self._segments(Frame.of(image))
        return segs, hit

    def _segments(self, frame: Frame) -> tuple[list[Segment], str, bool]:
        """Stage one -> (kept segments, their digest, cache hit). The cache holds the segmenter's raw masks (keyed by
        frame and segmenter config), and the area filter runs after it, so a tau_a sweep reuses the segmentation
        but never stale filtered lists. The mask digest hashes the packed entry once (not the masks again)."""
        from tea.segment.base import pack_segments, unpack_segments

        key = key_of("seg", frame.digest, self._segmenter_key())
        raw = self.seg_cache.get_bytes(key, ".npz")
        segs: list[Segment] | None = None
        if raw is not None:
            try:
                segs = unpack_segments(raw)
            except Exception:  # a torn or foreign entry: recompute
                segs, raw = None, None
        hit = segs is not None
        if segs is None and self.pool.enabled and getattr(self.segmenter, "poolable", False):
            from tea.draw_pool import segment_job

            raw = self.pool.submit(segment_job, self.segmenter, _pool_image(frame)).result()
            segs = unpack_segments(raw)
            with self._lock:
                self.stats["segmentations"] += 1
            self.seg_cache.put_bytes(key, raw, ".npz")
        elif segs is None:
            t0 = time.thread_time()
            segs = self.segmenter.segment(frame.array)
            dt = time.thread_time() - t0
            with self._lock:
                self.stats["segment_cpu_s"] += dt
                self.stats["segmentations"] += 1
            if self.seg_cache.enabled:
                raw = pack_segments(segs)
                self.seg_cache.put_bytes(key, raw, ".npz")
        h, w = segs[0].shape if segs else frame.shape[:2]
        keep = keep_by_area([s.area for s in segs], h, w, self.cfg.tau_a)
        kept = [segs[i] for i in keep]
        if raw is not None:
            masks_key = key_of(hashlib.sha256(raw).digest(), json.dumps(keep))
        else:  # no cache entry to name them: hash the kept masks themselves
            masks_key = key_of(*[np.packbits(s.mask).tobytes() for s in kept])
        return kept, masks_key, hit

    def overlays(self, frame: Frame, segments: list[Segment], masks_key: str) -> list[Frame]:
        """O_1..O_m' as lazy frames (drawn on first use), digests derived from frame, masks and colours."""
        c = self.cfg
        out = []

        def blended() -> np.ndarray:  # one blend per frame, shared by its overlays (drawn only if one is drawn)
            return frame.memo(("tint_all", tuple(c.c_u), c.alpha), lambda: tint_all(frame.array, c.c_u, c.alpha))

        colours = json.dumps([c.c_u, c.alpha])
        head = key_hasher("overlay", str(DRAW_VERSION), frame.digest, masks_key)  # the parts all O_i share, hashed once
        for i, s in enumerate(segments, start=1):
            d = key_hasher(str(i), colours, base=head).hexdigest()  # == key_of("overlay", ..., masks_key, str(i), colours)
            out.append(Frame.lazy(lambda s=s, i=i: draw_overlay(frame.array, blended(), s.mask, i), d))
        return out

    def map_frame(self, frame: Frame, tmap: TraversabilityMap, masks_key: str) -> Frame:
        c = self.cfg
        d = key_of("map", str(DRAW_VERSION), frame.digest, masks_key,
                   json.dumps([tmap.positive, tmap.negative, c.c_plus, c.c_minus, c.alpha, c.draw_zone_in_map,
                               c.t_z, c.b_z, c.h_z]))

        # the closure holds the masks, not ``tmap``: tmap.image is this frame, and a tmap <-> closure cycle would keep
        # every step's masks alive until a full garbage collection (RSS grew ~45 MB per 4 episodes)
        segs, pos, neg = tmap.segments, list(tmap.positive), list(tmap.negative)

        def make() -> np.ndarray:
            img = traversability_image(frame.array, segs, pos, neg, c.c_plus, c.c_minus, c.alpha)
            return draw_zone(img, c.t_z, c.b_z, c.h_z) if c.draw_zone_in_map else img

        return Frame.lazy(make, d)

    def classify(self, image: "Frame | np.ndarray", segments: list[Segment], masks_key: str | None = None
                 ) -> tuple[Classification, str, list[Frame], bool]:
        c = self.cfg
        frame = Frame.of(image)
        n = len(segments)
        if n == 0:
            return Classification("no segment passed the area filter", [], [], []), "", [], False
        if masks_key is None:
            masks_key = key_of(*[np.packbits(s.mask).tobytes() for s in segments])
        overlays = self.overlays(frame, segments, masks_key)
        key = key_of("cls", frame.digest, masks_key, self._classifier_key())
        hit = self.cls_cache.get_json(key)
        if hit is not None:
            return (Classification(hit["thought"], hit["positive"], hit["negative"], hit["problems"], hit.get("attempts", 1)),
                    hit["raw"], overlays, True)
        enc = getattr(self.classifier, "image_encoding", None)  # (format, quality) of a backend that sends bytes
        if enc and self.pool.enabled:  # draw and encode O_i in a worker process, in the format the request needs
            from tea.draw_pool import Deferred, overlay_job, pool_masks

            # submitted when the request first needs an overlay (never, on a reply-cache hit)
            job = Deferred(self.pool, overlay_job, _pool_image(frame), pool_masks(segments), segments[0].shape, c.c_u,
                           c.alpha, enc[0], enc[1], True)
            for i, o in enumerate(overlays):  # the worker sends data URLs: base64 made there, not here
                o.promise(enc[0], enc[1], _Item(job, i), as_data_url=True)
        messages = classifier_messages(frame, overlays, c.robot_identity)
        raws = []
        cls = None
        for _ in range(max(1, c.max_attempts)):
            reply = self.classifier.chat(messages, self.gen)
            raws.append(reply.text)
            cls = parse_classification(reply.text, n, c.unlisted, c.in_both)
            if first_tag(reply.text, "traversable_seg") is not None or first_tag(reply.text, "non-traversable_seg") is not None:
                break
            messages = messages + [
                Message.text("assistant", reply.text),
                Message.text("user", prompts.render("classify_reminder", problem="neither list tag was found", n_segments=n)),
            ]
        assert cls is not None
        cls.attempts = len(raws)
        raw = "\n\n----- repair -----\n\n".join(raws)
        self.cls_cache.put_json(key, {"thought": cls.thought, "positive": cls.positive, "negative": cls.negative,
                                      "problems": cls.problems, "raw": raw, "attempts": cls.attempts})
        return cls, raw, overlays, False

    def estimate(self, image: "Frame | np.ndarray") -> Estimate:
        """Stages one and two (they depend on the frame only)."""
        frame = Frame.of(image)
        t0 = time.perf_counter()
        segs, masks_key, seg_hit = self._segments(frame)
        t1 = time.perf_counter()
        cls, raw, overlays, cls_hit = self.classify(frame, segs, masks_key)
        t2 = time.perf_counter()
        tmap = TraversabilityMap(segs, cls.positive, cls.negative, thought=cls.thought, raw=raw)
        tmap.image = self.map_frame(frame, tmap, masks_key)
        return Estimate(tmap, tmap.image, overlays, {"segment_s": t1 - t0, "classify_s": t2 - t1},
                        {"segments": seg_hit, "classification": cls_hit}, cls.attempts, frame)

    def promise_map(self, est: Estimate, fmt: str, quality: int) -> bool:
        """Have the map O of ``est`` drawn and encoded in a draw-pool worker when its data URL for (``fmt``,
        ``quality``) is first asked for (the same bytes as drawing it here). False (nothing promised) without a pool,
        without segments, when the map has been drawn already or its data URL is made or promised."""
        from tea.draw_pool import Deferred, map_job, pool_masks

        c, tmap, m = self.cfg, est.tmap, est.map_image
        if not self.pool.enabled or not tmap.segments or est.frame is None or m.decoded or m.has_data_url(fmt, quality):
            return False
        zone = (c.t_z, c.b_z, c.h_z) if c.draw_zone_in_map else None
        # submitted when the rethink's request first needs it (never, on a reply-cache hit)
        job = Deferred(self.pool, map_job, _pool_image(est.frame), pool_masks(tmap.segments), tmap.segments[0].shape,
                       list(tmap.positive), list(tmap.negative), c.c_plus, c.c_minus, c.alpha, zone, fmt, quality)
        m.promise(fmt, quality, job, as_data_url=True)
        return True

    def judge(self, est: Estimate, action: str | None, map_encoding: tuple[str, int] | None = None) -> TEAResult:
        """Stage three for a decided action (callers skip rotations). With ``map_encoding`` (the decision backend's
        (format, quality)) and a draw pool, an alarm's map is drawn and encoded in a worker for the rethink."""
        c = self.cfg
        segs = est.tmap.segments
        if segs:
            h, w = segs[0].shape
            s_plus, s_minus = zone_scores(est.tmap, zone_mask(h, w, c.t_z, c.b_z, c.h_z))
        else:
            s_plus = s_minus = 0.0
        on = alarm(action, s_plus, s_minus, c.tau_plus, c.tau_minus, c.rule)
        if on and map_encoding:
            self.promise_map(est, *map_encoding)
        return TEAResult(on, s_plus, s_minus, est.tmap, est.map_image, est.overlays, dict(est.timings),
                         dict(est.cached), est.calls)

    def check(self, image: "Frame | np.ndarray", action: str | None) -> TEAResult:
        """Run the three stages for a decided action (callers skip rotations)."""
        return self.judge(self.estimate(image), action)
