"""TEA, the Traversability Estimation Alarm (paper section "TEA Module", SPEC section 5), as the paper reads:

    segment -> filter_segments -> overlays -> classify -> traversability map -> zone scores -> alarm -> rethink

Stage one: a segmenter S splits I into masks; masks with area < tau_a*h*w are dropped (``filter_segments``); each
kept mask i gets its overlay O_i (the mask filled in c_u on I, its number i in the corner). Stage two: a VLM, given
the robot identity R, I and O_1..O_m', answers rho_C, G+ and G- (``classify``); the map O tints G+ in c+ and G- in
c- on I. Stage three: S+ / S- are the shares of the trapezoidal alarming zone Z (sized from I: h x w) covered by the
union of G+ / G- masks (``zone_scores``), and the alarm rule A (``tea.method.alarm``) decides whether the
decision-maker rethinks with O (``tea.method.agent``).

The method only: ``tea.runtime.tea_executor.TEAExecutor`` adds the caches and worker processes from outside.

Cost: O_i and O are lazy ``Frame``s (drawn on first use) whose digests come from what they are made of; masks travel
as COCO RLE (``tea.core.masks``), decoded to pixels only to draw (``tea.method.draw``).
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np

from tea.core import masks
from tea.core.frames import PNG_SIGNATURE, jpeg_size, png_size
from tea.core.digest import key_hasher, key_of, source_version
from tea.core.geometry import B_Z, H_Z, T_Z, ZONE_RASTERS, zone_polygon, zone_rle
from tea.core.params import BYTE, NONNEG, ONE_UP, RATIO, UNIT
from tea.core.parsing import exact_tag, first_tag, parse_number_list
from tea.core.types import Frame, Segment, TraversabilityMap
from tea.method import draw, prompts
from tea.method.alarm import AlarmInput, AlarmRule, Bidirectional
from tea.method.draw import (LABELS, MAP_STYLES, TINTS, DrawStyle, draw_overlay, draw_zone, tint_all,
                             traversability_image)
from tea.method.filter import FILTER_ORDERS, filter_segments
from tea.vlm.base import ChatModel, GenerationConfig, Message, note_calls

# DRAW_VERSION (module end) is derived, not bumped: a digest of the drawing code's source, in every O_i / O digest.

PROMPT_NAMES = ["classify_system", "classify_user", "classify_reminder"]
UNLISTED_POLICIES = ("unknown", "non_traversable", "traversable")
# (G+ tag, G- tag) the classifier's prompt asks for and its parser reads
REPLY_TAGS = {"paper": ("traversable_seg", "non-traversable_seg"),
              "released": ("traversable_segments", "non-traversable_segments")}

BGR = tuple[int, int, int]


@dataclass(frozen=True)
class TEAConfig:
    """Paper hyperparameters as defaults (colours in BGR, as the paper gives them); ranges and choices are declared
    on the fields (``tea.core.params``). How a run executes TEA (speculation, worker processes) is
    ``tea.runtime.tea_executor.ExecutionConfig``: the config's ``tea`` section holds the fields of both."""

    tau_a: Annotated[float, UNIT] = 0.02
    c_u: Annotated[BGR, BYTE] = (210, 210, 255)
    c_plus: Annotated[BGR, BYTE] = (185, 225, 255)
    c_minus: Annotated[BGR, BYTE] = (210, 210, 255)
    alpha: Annotated[float, UNIT] = 0.5  # open: the paper does not give the blend factor of its overlays
    robot_identity: str = "This is a four-leg robotic dog."
    t_z: Annotated[float, RATIO] = T_Z
    b_z: Annotated[float, RATIO] = B_Z
    h_z: Annotated[float, RATIO] = H_Z
    unlisted: Literal[UNLISTED_POLICIES] = "unknown"  # a kept segment in neither list: counts in neither S+ nor S-
    in_both: Literal["non_traversable", "traversable", "unknown"] = "non_traversable"  # in both lists: cautious
    draw_zone_in_map: bool = False  # the paper's map O has no zone outline; evidence images always draw it
    max_attempts: Annotated[int, ONE_UP] = 2  # classifier calls when the reply has neither list tag
    # Where the paper is silent, the authors' released code (docs/fidelity.md); conf/config.yaml documents each.
    filter_strict: bool = False  # keep area > tau_a*h*w (released) instead of >= (the paper drops "less than")
    filter_order: Literal[FILTER_ORDERS] = "area"  # area: largest first (released) | segmenter: the segmenter's order
    filter_iou: Annotated[float, UNIT] | None = 0.9  # drop a mask with IoU > this with a kept one (released); None: all
    frame_size: Literal["frame", "camera"] = "frame"  # frame: the frame's h x w | camera: camera_size (released)
    camera_size: tuple[int, int] = (640, 360)  # (w, h) of frame_size=camera
    zone_raster: Literal[ZONE_RASTERS] = "released"  # released: row by row, int() edges | exact: pixel centres in Z
    round_to: Annotated[int, NONNEG] | None = 3  # S+ / S- rounded to this many decimals (released); None: exact
    border_px: Annotated[int, NONNEG] = 2  # overlay and map outlines in the tint colour (released: 2); 0: none
    label: Literal[LABELS] = "number"  # number: "n" in a white box (the paper) | segment: "segment #n" (released)
    tint: Literal[TINTS] = "truncate"  # truncate (released) | round
    map_style: Literal[MAP_STYLES] = "sequential"  # sequential: mask by mask, outlined (released) | union: G+ \ G-, G-
    classifier_message: Literal["tagged", "released"] = "tagged"  # tagged: tea's | released: R in <robot_information>
    classifier_tags: Literal["paper", "released"] = "paper"  # paper: <traversable_seg> | released: <..._segments>

    @property
    def style(self) -> DrawStyle:
        return DrawStyle(self.border_px, self.label, self.tint, self.map_style)


# ----------------------------------------------------------------------------- stage one


def digest_masks(segments: list[Segment]) -> str:
    """One key for a list of masks (what overlays, maps and classifications are keyed by): of their RLEs."""
    return key_of(*[x for s in segments for x in ("%dx%d" % masks.size(s.rle), s.rle["counts"])])


# ----------------------------------------------------------------------------- stage two


def with_reply_tags(text: str, tags: str) -> str:
    """A classifier prompt (written with the paper's tags) asking for the ``tags`` set of list tags instead."""
    if tags == "paper":
        return text
    pos_tag, neg_tag = REPLY_TAGS[tags]
    return re.sub(r"<(/?)(non-)?traversable_seg>",
                  lambda m: f"<{m.group(1)}{neg_tag if m.group(2) else pos_tag}>", text)


def classifier_messages(image: "Frame | np.ndarray", overlays: list, robot_identity: str, layout: str = "tagged",
                        tags: str = "paper") -> list[Message]:
    """System prompt P_sys^C (the paper's wording, asking for the ``tags`` reply tags) and user input
    P_usr^C(R, I, O_1..O_m'): ``tagged`` (tea: R in <robot_identity>, an <images> description, "Segment i:" before
    each O_i) or ``released`` (one text part, R in <robot_information>, then I, O_1..O_m')."""
    system = with_reply_tags(prompts.load("classify_system"), tags)
    if layout == "released":
        return [Message.text("system", system),
                Message("user", [f"<robot_information> {robot_identity.strip()} </robot_information>", image, *overlays])]
    text = with_reply_tags(prompts.render("classify_user", robot_identity=robot_identity.strip(),
                                          n_segments=len(overlays)), tags)
    user: list = [text, image]
    for i, o in enumerate(overlays, start=1):
        user += [f"Segment {i}:", o]
    user.append("</images>")
    return [Message.text("system", system), Message("user", user)]


@dataclass
class Classification:
    thought: str
    positive: list[int]
    negative: list[int]
    problems: list[str] = field(default_factory=list)
    attempts: int = 0  # classifier calls it took (also when later served from the cache: logical calls)


def released_numbers(body: str | None) -> tuple[list[int], list[str]]:
    """The released parser's reading of a list tag: comma-separated items, each read by its trailing number
    (``segment #3`` -> 3); an item without one is dropped and reported (the released code stops there)."""
    if body is None:
        return [], ["missing tag"]
    items = [(x, re.search(r"\d+$", x)) for x in (x.strip() for x in body.split(",")) if x]
    return [int(m.group()) for _, m in items if m], [f"no trailing number in {x[:40]!r}" for x, m in items if not m]


def parse_classification_released(text: str, n: int) -> Classification:
    """The released classifier's reading: <thought_summary>, <traversable_segments>, <non-traversable_segments>
    (else <non_traversable_segments>); a segment in neither list is unknown, one in both non-traversable (the
    later assignment wins). Numbers outside 1..n are dropped and reported (the released code indexes with them)."""
    thought = exact_tag(text, "thought_summary") or ""
    pos_body = exact_tag(text, "traversable_segments")
    neg_body = exact_tag(text, "non-traversable_segments")
    if neg_body is None:
        neg_body = exact_tag(text, "non_traversable_segments")
    pos_raw, p1 = released_numbers(pos_body)
    neg_raw, p2 = released_numbers(neg_body)
    problems = [f"traversable_segments: {p}" for p in p1] + [f"non-traversable_segments: {p}" for p in p2]
    bad = sorted({x for x in pos_raw + neg_raw if not 1 <= x <= n})
    if bad:
        problems.append(f"numbers out of range 1..{n}: {bad}")
    neg = {x for x in neg_raw if 1 <= x <= n}
    pos = {x for x in pos_raw if 1 <= x <= n} - neg
    return Classification(thought, sorted(pos), sorted(neg), problems)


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


# ----------------------------------------------------------------------------- stage three


def zone_scores(tmap: TraversabilityMap, zone: "np.ndarray | masks.RLE") -> tuple[float, float]:
    """S+ = |(∪ G+ masks) ∩ Z| / |Z| and S- likewise (a pixel in overlapping masks counts once per union), from
    the masks' RLEs; ``zone`` is Z as a bool mask or its RLE (``tea.core.geometry.zone_rle``)."""
    z = zone if isinstance(zone, dict) else masks.encode(zone)
    z_count = masks.area(z)
    if z_count == 0:
        return 0.0, 0.0
    shape = masks.size(z)

    def share(numbers: list[int]) -> float:
        return masks.intersection_area(tmap.union_rle(numbers, shape), z) / z_count if numbers else 0.0

    return share(tmap.positive), share(tmap.negative)


def rounded(x: float, round_to: int | None) -> float:
    """S+ / S- as the alarm compares them: rounded to ``round_to`` decimals (the released code: 3), or exact."""
    return x if round_to is None else round(x, int(round_to))


# ----------------------------------------------------------------------------- the module


class Pending:
    """Stages one and two of a step's frame, computed when collected: ``result()`` gives the estimate, the seconds it
    took, and the seconds the step waited for it beyond the decision (None: it ran in the step's own order)."""

    def __init__(self, compute):
        self._compute = compute

    def result(self) -> tuple["Estimate", float, float | None]:
        t0 = time.perf_counter()
        est = self._compute()
        return est, time.perf_counter() - t0, None

    def discard(self) -> bool:
        """Drop it (the decision was a rotation); True when work already started is thrown away."""
        return False


@dataclass
class Estimate:
    """Stages one and two for one frame (independent of the decision, so it can run while the decision is made)."""

    tmap: TraversabilityMap
    map_image: Frame  # lazy: drawn only for a rethink or evidence
    overlays: list[Frame]  # lazy O_i
    timings: dict[str, float]
    cached: dict[str, bool]
    calls: int
    frame: Frame  # the frame I (what a worker job for the map needs)
    size: tuple[int, int]  # (h, w) the area threshold and the zone Z are shares of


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


class TEAModule:
    """The three stages for one robot R (``cfg``), one segmenter S, one classifier VLM and one alarm rule A.

    ``estimate(I)`` runs stages one and two (they depend on the frame only); ``judge(estimate, a)`` runs stage three
    for a decided action a; ``check(I, a)`` both. The methods ``segment`` (S(I)) and ``ask`` (the classifier's
    reply) are where an executor adds caches and worker processes (``tea.runtime.tea_executor``)."""

    def __init__(self, segmenter: Any, classifier: ChatModel, cfg: TEAConfig | None = None,
                 gen: GenerationConfig | None = None, rule: AlarmRule | None = None):
        self.segmenter = segmenter
        self.classifier = classifier
        self.cfg = cfg or TEAConfig()
        self.gen = gen or GenerationConfig()
        self.rule: AlarmRule = rule if rule is not None else Bidirectional()  # stage three's A (tea.method.alarm)

    def close(self) -> None:
        """Release what an executor holds (worker processes); nothing here."""

    def size(self, frame: Frame) -> tuple[int, int]:
        """(h, w) the area threshold tau_a*h*w and the zone Z are taken over: the frame's (from its file's header while
        it is not decoded: no pixels needed), or the camera's (``frame_size=camera``, the released code's), which the
        frame must then have."""
        wh, data = None, frame.source
        if not frame.decoded and data is not None and frame.source_format is not None:
            wh = png_size(data) if data[:8] == PNG_SIGNATURE else jpeg_size(data)
        h, w = (int(wh[1]), int(wh[0])) if wh is not None else (int(frame.shape[0]), int(frame.shape[1]))
        c = self.cfg
        if c.frame_size != "camera":
            return h, w
        cw, ch = int(c.camera_size[0]), int(c.camera_size[1])
        if (h, w) != (ch, cw):
            raise ValueError(f"tea.frame_size=camera expects {cw}x{ch} frames (tea.camera_size), got {w}x{h}")
        return ch, cw

    # ------------------------------------------------------------------------- stage one

    def segment(self, frame: Frame) -> tuple[list[Segment], bool]:
        """S(I): the segmenter's masks, and whether they came from a cache (never here)."""
        return self.segmenter.segment(frame.array), False

    def segments(self, image: "Frame | np.ndarray") -> tuple[list[Segment], str, bool]:
        """Stage one's masks: S(I) filtered (``filter_segments``: area >= tau_a*h*w, numbered 1..m') -> (kept
        segments, their digest, whether S(I) came from a cache)."""
        frame = Frame.of(image)
        raw, hit = self.segment(frame)
        c = self.cfg
        kept = filter_segments(raw, *self.size(frame), c.tau_a, c.filter_strict, c.filter_order, c.filter_iou)
        return kept, digest_masks(kept), hit

    def overlays(self, frame: Frame, segments: list[Segment], masks_key: str) -> list[Frame]:
        """O_1..O_m': mask i filled in c_u on I, its number i in the corner; lazy frames (drawn on first use) whose
        digests come from frame, masks and colours."""
        c = self.cfg
        style = c.style
        trunc = style.tint == "truncate"
        out = []

        def blended() -> np.ndarray:  # one blend per frame, shared by its overlays (drawn only if one is drawn)
            return frame.memo(("tint_all", tuple(c.c_u), c.alpha, trunc),
                              lambda: tint_all(frame.array, c.c_u, c.alpha, trunc))

        colours = json.dumps([c.c_u, c.alpha, style.key()])
        head = key_hasher("overlay", DRAW_VERSION, frame.digest, masks_key)  # the parts all O_i share, hashed once
        for i, s in enumerate(segments, start=1):
            d = key_hasher(str(i), colours, base=head).hexdigest()  # == key_of("overlay", ..., masks_key, str(i), colours)
            out.append(Frame.lazy(lambda s=s, i=i: draw_overlay(frame.array, blended(), s.mask, i, c.c_u, style), d))
        return out

    # ------------------------------------------------------------------------- stage two

    def classify(self, image: "Frame | np.ndarray", segments: list[Segment], masks_key: str
                 ) -> tuple[Classification, str, list[Frame], bool]:
        """(rho_C, G+, G-) for the kept segments -> (classification, raw reply, O_1..O_m', whether from a cache)."""
        frame = Frame.of(image)
        if not segments:
            return Classification("no segment passed the area filter", [], [], []), "", [], False
        overlays = self.overlays(frame, segments, masks_key)
        cls, raw, hit = self.ask(frame, segments, overlays, masks_key)
        return cls, raw, overlays, hit

    def ask(self, frame: Frame, segments: list[Segment], overlays: list[Frame], masks_key: str
            ) -> tuple[Classification, str, bool]:
        """The classifier VLM on P_sys^C and P_usr^C(R, I, O_1..O_m'), re-asked (``max_attempts``) while its reply
        has neither list tag -> (classification, raw replies, False: not from a cache)."""
        c = self.cfg
        n = len(segments)
        messages = classifier_messages(frame, overlays, c.robot_identity, c.classifier_message, c.classifier_tags)
        raws = []
        cls = None
        for _ in range(max(1, c.max_attempts)):
            try:
                reply = self.classifier.chat(messages, self.gen)
            except Exception as e:  # the calls this classification made, the failed one included
                note_calls(e, len(raws) + 1)
                raise
            raws.append(reply.text)
            cls = (parse_classification_released(reply.text, n) if c.classifier_tags == "released"
                   else parse_classification(reply.text, n, c.unlisted, c.in_both))
            if sum(p.endswith(": missing tag") for p in cls.problems) < 2:  # a list tag was found
                break
            reminder = prompts.render("classify_reminder", problem="neither list tag was found", n_segments=n)
            messages = messages + [Message.text("assistant", reply.text),
                                   Message.text("user", with_reply_tags(reminder, c.classifier_tags))]
        assert cls is not None
        cls.attempts = len(raws)
        return cls, "\n\n----- repair -----\n\n".join(raws), False

    def map_frame(self, frame: Frame, tmap: TraversabilityMap, masks_key: str) -> Frame:
        """The traversability map O: G+ tinted c+ and G- tinted c- on I (lazy; its digest from what it is made of)."""
        c = self.cfg
        d = key_of("map", DRAW_VERSION, frame.digest, masks_key,
                   json.dumps([tmap.positive, tmap.negative, c.c_plus, c.c_minus, c.alpha, c.draw_zone_in_map,
                               c.t_z, c.b_z, c.h_z, c.style.key()]))

        # the closure holds the masks, not ``tmap``: tmap.image is this frame, and a tmap <-> closure cycle would
        # keep every step's masks alive until a full garbage collection
        segs, pos, neg = tmap.segments, list(tmap.positive), list(tmap.negative)

        def make() -> np.ndarray:
            img = traversability_image(frame.array, segs, pos, neg, c.c_plus, c.c_minus, c.alpha, c.style)
            return draw_zone(img, c.t_z, c.b_z, c.h_z) if c.draw_zone_in_map else img

        return Frame.lazy(make, d)

    def start(self, frame: Frame, previous_action: str | None = None) -> "Pending":
        """Stages one and two of ``frame``, collected with ``result()`` after a decided [FORWARD] or [STOP], dropped
        with ``discard()`` otherwise: here run when collected (the paper's order); an executor may start them at once,
        concurrently with the decision, predicting from ``previous_action``, with the same result."""
        return Pending(lambda: self.estimate(frame))

    def estimate(self, image: "Frame | np.ndarray") -> Estimate:
        """Stages one and two (they depend on the frame only)."""
        frame = Frame.of(image)
        t0 = time.perf_counter()
        segs, masks_key, seg_hit = self.segments(frame)
        t1 = time.perf_counter()
        cls, raw, overlays, cls_hit = self.classify(frame, segs, masks_key)
        t2 = time.perf_counter()
        tmap = TraversabilityMap(segs, cls.positive, cls.negative, thought=cls.thought, raw=raw)
        tmap.image = self.map_frame(frame, tmap, masks_key)
        return Estimate(tmap, tmap.image, overlays, {"segment_s": t1 - t0, "classify_s": t2 - t1},
                        {"segments": seg_hit, "classification": cls_hit}, cls.attempts, frame, self.size(frame))

    # ------------------------------------------------------------------------- stage three

    def scores(self, est: Estimate) -> tuple[float, float, "masks.RLE | None"]:
        """(S+, S-, Z): the zone Z (t_z, b_z, h_z on the frame's h x w) and the shares of it the G+ / G- unions
        cover, rounded as ``round_to`` says; Z is None (and S+ = S- = 0) when no mask was kept."""
        c = self.cfg
        segs = est.tmap.segments
        if not segs:
            return 0.0, 0.0, None
        h, w = est.size
        bad = next((s.shape for s in segs if tuple(s.shape) != (h, w)), None)
        if bad is not None:
            raise ValueError(f"the segmenter returned {bad[1]}x{bad[0]} masks for a {w}x{h} frame")
        zone = zone_rle(h, w, c.t_z, c.b_z, c.h_z, c.zone_raster)
        s_plus, s_minus = zone_scores(est.tmap, zone)
        return rounded(s_plus, c.round_to), rounded(s_minus, c.round_to), zone

    def judge(self, est: Estimate, action: str | None, map_encoding: tuple[str, int] | None = None,
              tick: int | None = None) -> TEAResult:
        """Stage three for a decided action a (callers skip rotations): S+ / S- over Z, then A(a, S+, S-, ...).
        ``map_encoding`` (the decision backend's (format, quality)) lets an executor prepare the map O for the
        rethink; unused here."""
        s_plus, s_minus, zone = self.scores(est)
        on = bool(self.rule(AlarmInput(action, s_plus, s_minus, est.tmap, zone, tick)))
        return TEAResult(on, s_plus, s_minus, est.tmap, est.map_image, est.overlays, dict(est.timings),
                         dict(est.cached), est.calls)

    def check(self, image: "Frame | np.ndarray", action: str | None, tick: int | None = None) -> TEAResult:
        """Run the three stages for a decided action (callers skip rotations)."""
        return self.judge(self.estimate(image), action, tick=tick)


# what determines the drawn bytes: the drawing functions, the zone's polygon and the two methods that call them; an
# edit of any changes every overlay / map digest, so no reply cache serves a reply to differently drawn pixels
DRAWING_SOURCES = (draw, zone_polygon, TEAModule.overlays, TEAModule.map_frame)
DRAW_VERSION = source_version(*DRAWING_SOURCES)
