"""The A2A evaluation protocol (SPEC section 3) as pure functions over ``tea.core`` (nothing else of ``tea``).

Open loop: the agent's actions never change what it sees, so an episode is scored from its predictions
alone (tick -> raw action string, or None when the reply had no action tag):

1. ``prediction_right``  each prediction against the label segment that holds at its time;
2. ``find_stop``  scan t = 2.0, 2.2, ... <= label stop time for the agent's STOP (``valid_stop``) or a
                  window of mostly-wrong predictions (``deviation``); neither: ``no_stop``;
3. ``nav_error``  FORWARD label time left between the stop and the label stop, scaled by the path length;
4. ``isr``        subtasks done at the stop, with the published overrides;
5. ``aggregate`` / ``breakdown`` / ``format_table``  plain means and the paper's tables.

All comparisons run on integer ticks (t = 0.2 k s) and integer milliseconds, never on float times, so
0.6 s or 12.4 s never miss because of rounding. ``OnlineVerdict`` runs the same scan incrementally so the
agent loop can stop calling models as soon as the verdict can no longer change.

Rescore a run folder: ``tea-eval DATA_ROOT RUN_DIR [--protocol a2a]`` (``tea.eval.cli``, a layer above).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping, Sequence

from tea.core.records import ErrorRecord, error_rows
from tea.core.types import (
    EpisodeResult,
    GROUND_CATEGORIES,
    SCENES,
    STEP_MS,
    FORWARD,
    STOP,
    Episode,
    LabelSpan,
    WAIT,
    tick_ms,
    tick_time,
    time_to_tick,
    to_ms,
)
from tea.score import stats

VERDICT_TYPES: tuple[str, ...] = ("valid_stop", "deviation", "no_stop")
WINDOW_RULES: tuple[str, ...] = ("fraction", "all_wrong")
BREAKDOWNS: tuple[str, ...] = ("subtasks", "scene", "ground")

# --------------------------------------------------------------------------- protocols


@dataclass(frozen=True)
class Protocol:
    """One variant of the A2A scoring rules. Times must lie on the 0.2 s grid (checked on creation)."""

    name: str
    delta_s: float = 4.0  # sliding-window width: predictions with max(0, t - delta) <= time <= t
    accuracy: float = 0.5  # "fraction" rule: deviation when right / n < accuracy
    success_m: float = 2.0  # SR = 1 iff NE < success_m
    speed_mps: float = 1.3  # NE = t1 * speed when the path length is unknown (<= 0)
    scan_start_s: float = 2.0  # first scanned time
    deviation_offset_s: float = 2.0  # deviation found at t -> stop_t = t - offset
    window_rule: str = "fraction"  # "fraction" | "all_wrong" (no prediction in the window is right)
    empty_window_deviates: bool = False  # v0 quirk: all() over an empty window is True
    horizon_s: float = 0.4  # the reference loop queried the agent until label stop + horizon
    description: str = ""

    def __post_init__(self) -> None:
        if self.window_rule not in WINDOW_RULES:
            raise ValueError(f"protocol {self.name!r}: window_rule must be one of {WINDOW_RULES}")
        for attr in ("delta_s", "scan_start_s", "deviation_offset_s", "horizon_s"):
            value = getattr(self, attr)
            if value < 0:
                raise ValueError(f"protocol {self.name!r}: {attr} must be >= 0, got {value}")
            try:
                time_to_tick(value)
            except ValueError:
                raise ValueError(f"protocol {self.name!r}: {attr}={value} is not on the 0.2 s grid") from None

    # tick versions of the times, so the scan never touches floats
    @property
    def delta_ticks(self) -> int:
        return time_to_tick(self.delta_s)

    @property
    def scan_start_tick(self) -> int:
        return time_to_tick(self.scan_start_s)

    @property
    def deviation_offset_ticks(self) -> int:
        return time_to_tick(self.deviation_offset_s)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


A2A = Protocol(
    name="a2a",
    description="A2A default (SPEC 3): scan from 2.0 s, 4 s window, deviation when < 50% right "
    "(stop_t = t - 2 s), success NE < 2 m",
)
A2A_V0 = Protocol(
    name="a2a_v0",
    delta_s=2.0,
    scan_start_s=0.0,
    success_m=3.0,
    window_rule="all_wrong",
    deviation_offset_s=2.0,
    empty_window_deviates=True,
    description="oldest variant: scan from 0 s, 2 s window, deviation when no prediction in it is right "
    "(an empty window counts; stop_t = t - 2 s, may be negative), success NE < 3 m",
)
A2A_V1 = Protocol(
    name="a2a_v1",
    scan_start_s=4.0,
    description="intermediate variant: as a2a but the scan starts at 4.0 s (= the window width)",
)
PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (A2A, A2A_V0, A2A_V1)}


def get_protocol(name: str | Protocol) -> Protocol:
    """Look a protocol up by name (a Protocol passes through)."""
    if isinstance(name, Protocol):
        return name
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise ValueError(
            f"unknown evaluation protocol {name!r}; valid names: {', '.join(sorted(PROTOCOLS))}"
        ) from None


# --------------------------------------------------------------------------- 1. each prediction right?


def _segment_index(labels: Sequence[LabelSpan], ms: int) -> int | None:
    """First segment with start <= t < end (first match in file order, as the published code)."""
    for i, span in enumerate(labels):
        if span.start_ms <= ms < span.end_ms:
            return i
    return None


def label_action_at(labels: Sequence[LabelSpan], tick: int) -> str | None:
    """The label action that holds at ``tick`` (None outside every segment)."""
    i = _segment_index(labels, tick_ms(tick))
    return None if i is None else labels[i].action


def prediction_right(labels: Sequence[LabelSpan], tick: int, action: str | None) -> bool:
    """Is the prediction ``action`` at ``tick`` right? Raw string comparison, as in ``predict.json``."""
    i = _segment_index(labels, tick_ms(tick))
    if i is None:
        return False
    label = labels[i].action
    if label == WAIT:
        # Published quirk: a first-segment WAIT has previous action None, so a null prediction is right
        # there. A missing next segment never matches (it cannot happen: the last segment is STOP).
        prev = labels[i - 1].action if i > 0 else None
        if action == prev:
            return True
        return i + 1 < len(labels) and action == labels[i + 1].action
    return action is not None and action == label


# --------------------------------------------------------------------------- 2. find the stop


@dataclass(frozen=True)
class StopVerdict:
    """Outcome of the stop scan. ``scan_tick``: the scanned tick that decided (None for no_stop);
    ``stop_tick``/``stop_t``: where the agent is deemed to have stopped (None for no_stop)."""

    type: str  # "valid_stop" | "deviation" | "no_stop"
    stop_t: float | None
    scan_tick: int | None
    stop_tick: int | None = None
    window_right: int | None = None  # deviation: right predictions in the deciding window
    window_size: int | None = None


NO_STOP = StopVerdict("no_stop", None, None)


def scan_end_tick(labels: Sequence[LabelSpan]) -> int:
    """The last scanned tick: the last tick at or before the label stop time."""
    return labels[-1].start_ms // STEP_MS


def horizon_tick(labels: Sequence[LabelSpan], protocol: Protocol = A2A) -> int:
    """The reference loop's last tick: the last tick <= label stop + 0.4 s (added in integer ms)."""
    return (labels[-1].start_ms + to_ms(protocol.horizon_s)) // STEP_MS


class _Judged:
    """Predictions with their judgements, cached per tick (each is judged once)."""

    def __init__(self, labels: Sequence[LabelSpan]):
        self.labels = labels
        self.actions: dict[int, str | None] = {}
        self.right: dict[int, bool] = {}

    def add(self, tick: int, action: str | None) -> None:
        self.actions[tick] = action
        self.right[tick] = prediction_right(self.labels, tick, action)


def _scan_step(judged: _Judged, k: int, protocol: Protocol) -> StopVerdict | None:
    """The scan at tick k. Reads only predictions at ticks in [k - delta, k]: the basis of online mode."""
    if k in judged.actions and judged.actions[k] == STOP:
        return StopVerdict("valid_stop", tick_time(k), k, k)
    lo = max(0, k - protocol.delta_ticks)
    window = [judged.right[j] for j in range(lo, k + 1) if j in judged.right]
    n, right = len(window), sum(window)
    if n == 0:
        deviates = protocol.empty_window_deviates
    elif protocol.window_rule == "all_wrong":
        deviates = right == 0
    else:
        deviates = right / n < protocol.accuracy  # the published float expression, bit-exact
    if deviates:
        s = k - protocol.deviation_offset_ticks
        return StopVerdict("deviation", tick_time(s), k, s, right, n)
    return None


def find_stop(
    labels: Sequence[LabelSpan], predictions: Mapping[int, str | None], protocol: Protocol = A2A
) -> StopVerdict:
    """Scan ticks scan_start .. last tick <= label stop time (inclusive) for the first decisive one.

    A STOP before the scan start or after the label stop time never counts; predictions at any tick
    (also before the scan start) fill the windows.
    """
    judged = _Judged(labels)
    for k, a in predictions.items():
        judged.add(int(k), a)
    for k in range(protocol.scan_start_tick, scan_end_tick(labels) + 1):
        verdict = _scan_step(judged, k, protocol)
        if verdict is not None:
            return verdict
    return NO_STOP


# --------------------------------------------------------------------------- 3. navigation error


def forward_ms(labels: Sequence[LabelSpan], start_ms: int, end_ms: int) -> int:
    """Milliseconds of FORWARD label time overlapping [start, end]."""
    total = 0
    for span in labels:
        if span.action == FORWARD:
            total += max(0, min(span.end_ms, end_ms) - max(span.start_ms, start_ms))
    return total


def nav_error(labels: Sequence[LabelSpan], stop_t: float, length: float, protocol: Protocol = A2A) -> float:
    """NE in metres for an agent that stopped at ``stop_t`` (unrounded; ``evaluate_episode`` rounds).

    t1 = FORWARD time in [stop_t, label stop], t2 = FORWARD time in [0, label stop];
    NE = t1 / t2 * length if length > 0 (t2 = 0 gives 0), else t1 * speed.
    """
    stop_ms = labels[-1].start_ms
    t1 = forward_ms(labels, to_ms(stop_t), stop_ms)
    if length is not None and length > 0:
        t2 = forward_ms(labels, 0, stop_ms)
        return (t1 / t2) * float(length) if t2 > 0 else 0.0
    return (t1 / 1000.0) * protocol.speed_mps


# --------------------------------------------------------------------------- 4. ISR


def isr(
    states_log: Sequence[tuple[int, Sequence[str]]] | None,
    stop_t: float | None,
    total: int,
    verdict_type: str,
    success: bool,
) -> tuple[int, int]:
    """(done, total): subtasks ``done`` in the states logged at the latest tick <= stop_t (first entry
    among equal ticks, as published; nothing logged: 0). Overrides: no_stop -> total - 1 (never below
    0), success -> total."""
    total = max(0, int(total))
    if verdict_type == "no_stop":
        return max(0, total - 1), total
    if success:
        return total, total
    done = 0
    if states_log and stop_t is not None:
        limit = to_ms(stop_t)
        best: int | None = None
        for tick, states in states_log:
            if tick_ms(tick) <= limit and (best is None or tick > best):
                best = tick
                done = sum(1 for s in states if s == "done")
    return min(done, total), total


# --------------------------------------------------------------------------- episodes


def evaluate_verdict(
    episode: Episode,
    verdict: StopVerdict,
    states_log: Sequence[tuple[int, Sequence[str]]] | None = None,
    n_subtasks: int | None = None,
    protocol: Protocol = A2A,
) -> EpisodeResult:
    """Score an episode from an already found stop verdict (the online loop holds one)."""
    labels = episode.labels
    if verdict.type == "no_stop":
        sr, ne, stop_t = 0, 0.0, episode.label_stop_time
    else:
        stop_t = verdict.stop_t
        raw = nav_error(labels, stop_t, episode.length, protocol)
        sr = int(raw < protocol.success_m)  # decided on the unrounded NE, as published
        ne = round(raw, 3)
    total = n_subtasks
    if total is None:  # no STL: the log's list length is the next best count
        total = len(states_log[-1][1]) if states_log else 0
    done_total = isr(states_log, stop_t, total, verdict.type, bool(sr))
    return EpisodeResult(
        episode_id=episode.episode_id, SR=sr, NE=ne, ISR=done_total, stop_t=float(stop_t),
        type=verdict.type, path_length=float(episode.length), label_stop_time=float(episode.label_stop_time),
        scene=episode.scene, ground=episode.ground, n_subtasks=n_subtasks, scan_tick=verdict.scan_tick,
    )


def evaluate_episode(
    episode: Episode,
    predictions: Mapping[int, str | None],
    states_log: Sequence[tuple[int, Sequence[str]]] | None = None,
    n_subtasks: int | None = None,
    protocol: Protocol = A2A,
) -> EpisodeResult:
    """Score one episode: find the stop, NE (rounded to 3 decimals after SR is decided), SR, ISR.

    ``n_subtasks``: the STL length (ISR total, subtask breakdown); None: taken from the log if any.
    """
    verdict = find_stop(episode.labels, predictions, protocol)
    return evaluate_verdict(episode, verdict, states_log, n_subtasks, protocol)


# --------------------------------------------------------------------------- online verdict


class OnlineVerdict:
    """``find_stop`` run incrementally, for a loop that queries the agent tick by tick.

    The reference loop queried ticks 0 .. ``horizon_tick`` (label stop + 0.4 s) or until the agent's
    ``max_stops``-th STOP (inclusive), and scored all predictions made. The scan step at tick k reads only
    predictions at ticks <= k, so after ``observe(c, ...)`` every scan step k <= c is final. ``observe``
    returns True (and ``fixed`` turns True) as soon as
      * a scan step k <= c decided (valid_stop / deviation), or
      * c >= the last scanned tick (the whole scan is known: the verdict may be no_stop), or
      * the ``max_stops``-th STOP arrived: the reference loop ends there, so the rest of the scan runs
        on the predictions already made (a later window can still find a deviation).
    Stopping the queries at that tick gives the same find_stop / NE / SR / ISR as the full reference loop
    (ISR reads states logged at ticks <= stop tick <= the fixing tick). ``fixed`` is True from the start
    when nothing is scanned (label stop before the scan start). Calls after ``fixed`` are ignored.
    Ticks must increase; skipped ticks count as no prediction, exactly as in ``find_stop``.
    """

    def __init__(
        self,
        episode_or_labels: Episode | Sequence[LabelSpan],
        protocol: Protocol | str = A2A,
        max_stops: int | None = 3,
    ):
        labels = getattr(episode_or_labels, "labels", episode_or_labels)
        self.labels: tuple[LabelSpan, ...] = tuple(labels)
        if not self.labels:
            raise ValueError("OnlineVerdict needs at least one label segment")
        self.protocol = get_protocol(protocol)
        self.max_stops = max_stops
        self.scan_start_tick = self.protocol.scan_start_tick
        self.scan_end_tick = scan_end_tick(self.labels)
        self.horizon_tick = horizon_tick(self.labels, self.protocol)
        self.predictions: dict[int, str | None] = {}
        self.n_stops = 0
        self.last_tick: int | None = None
        self.reason: str | None = None  # "decided" | "scan_end" | "max_stops" once fixed
        self._judged = _Judged(self.labels)
        self._next_scan = self.scan_start_tick  # the first scan step not run yet
        self._decided: StopVerdict | None = None
        self._final: StopVerdict | None = None
        if self._next_scan > self.scan_end_tick:
            self._fix("scan_end", NO_STOP)

    @property
    def fixed(self) -> bool:
        return self._final is not None

    @property
    def verdict(self) -> StopVerdict:
        """Final once ``fixed``; before that, the verdict if the loop ended now (= find_stop so far)."""
        if self._final is not None:
            return self._final
        return self._decided or self._finish_scan()

    def observe(self, tick: int, action: str | None) -> bool:
        """Record the prediction at ``tick``; True once the verdict can no longer change."""
        if self._final is not None:
            return True
        tick = int(tick)
        if self.last_tick is not None and tick <= self.last_tick:
            raise ValueError(f"ticks must increase: got {tick} after {self.last_tick}")
        self.last_tick = tick
        self.predictions[tick] = action
        self._judged.add(tick, action)
        self.n_stops += action == STOP
        # every scan step <= tick is final now: run them
        while self._next_scan <= min(tick, self.scan_end_tick):
            v = _scan_step(self._judged, self._next_scan, self.protocol)
            self._next_scan += 1
            if v is not None:
                self._fix("decided", v)
                return True
        if tick >= self.scan_end_tick:
            self._fix("scan_end", NO_STOP)
        elif self.max_stops is not None and self.n_stops >= self.max_stops:
            self._fix("max_stops", self._finish_scan())
        return self.fixed

    def _finish_scan(self) -> StopVerdict:
        """The remaining scan steps with no further predictions."""
        for k in range(self._next_scan, self.scan_end_tick + 1):
            v = _scan_step(self._judged, k, self.protocol)
            if v is not None:
                return v
        return NO_STOP

    def _fix(self, reason: str, verdict: StopVerdict) -> None:
        self.reason, self._final = reason, verdict


# --------------------------------------------------------------------------- aggregation and tables


def aggregate(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Benchmark numbers: SR and NE are plain means over all episodes (no_stop NE = 0 included),
    ISR = sum(done) / sum(total), with their uncertainty (``tea.score.stats.describe``). Empty input gives None
    metrics."""
    n = len(results)
    done = sum(r.ISR[0] for r in results)
    total = sum(r.ISR[1] for r in results)
    types = {t: 0 for t in VERDICT_TYPES}
    for r in results:
        types[r.type] = types.get(r.type, 0) + 1
    return {
        "count": n,
        "SR": sum(r.SR for r in results) / n if n else None,
        "NE": sum(r.NE for r in results) / n if n else None,
        "ISR": done / total if total else None,
        "ISR_done": done,
        "ISR_total": total,
        "types": types,
        # SR's Wilson interval, NE's standard error, NE / ISR over the episodes that stopped, the no-stop rate
        **stats.describe([r.SR for r in results], [r.NE for r in results], [r.ISR for r in results],
                         [r.type for r in results]),
    }


def _subtask_group(n: int | None) -> str:
    if n == 2:
        return "low"
    if n is not None and n >= 3:
        return "high"
    return "other"  # unknown or 1 subtask: in "all" only


def _group_keys(results: Sequence[EpisodeResult], by: str) -> tuple[list[str], list[str]]:
    """(canonical keys in table order, group of each result)."""
    if by == "subtasks":
        return ["low", "high"], [_subtask_group(r.n_subtasks) for r in results]
    if by == "scene":
        return list(SCENES), [r.scene or "unknown" for r in results]
    if by == "ground":
        return list(GROUND_CATEGORIES), [r.ground or "unknown" for r in results]
    raise ValueError(f"breakdown by {by!r}: choose one of {BREAKDOWNS}")


def breakdown(results: Sequence[EpisodeResult], by: str) -> dict[str, dict[str, Any]]:
    """``aggregate`` per group, in table order, then "all".

    subtasks: low (2 subtasks, from the STL length), high (>= 3), other (unknown/1; only if present);
    scene: SPEC order farm .. village; ground: paved_road, dirt, meadow, sparse_plant, unknown (if present).
    Canonical groups are always listed (count 0, None metrics when empty).
    """
    keys, groups = _group_keys(results, by)
    extra = sorted({g for g in groups if g not in keys})
    out: dict[str, dict[str, Any]] = {}
    for key in keys + extra:
        out[key] = aggregate([r for r, g in zip(results, groups) if g == key])
    out["all"] = aggregate(list(results))
    return out


_GROUP_TITLES = {
    "low": "low (2 subtasks)", "high": "high (>=3)", "other": "other", "all": "all",
    "paved_road": "Paved Road", "dirt": "Dirt", "meadow": "Meadow", "sparse_plant": "Sparse Plant",
}


def fmt_rate(x: float | None) -> str:
    """SR / ISR for display: 3 significant digits (0.833, 1.00, 0.0500)."""
    return "-" if x is None else f"{x:#.3g}"


def fmt_m(x: float | None, unit: bool = True) -> str:
    """NE for display: 2 decimals and the unit."""
    return "-" if x is None else f"{x:.2f}" + (" m" if unit else "")


def fmt_ci(ci: Sequence[float] | None) -> str:
    return "-" if not ci else f"[{fmt_rate(ci[0])}, {fmt_rate(ci[1])}]"


def fmt_pm(x: float | None, se: float | None, unit: bool = True) -> str:
    """NE +- its standard error: ``1.23 +- 0.10 m``."""
    if x is None:
        return "-"
    return f"{x:.2f}" + (f" ± {se:.2f}" if se is not None else "") + (" m" if unit else "")


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table, each column as wide as its widest cell."""
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]
    line = lambda cells: "| " + " | ".join(str(c).ljust(w) for c, w in zip(cells, widths)) + " |"  # noqa: E731
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(header), sep] + [line(r) for r in rows])


TABLE_HEADER = ["SR", "SR 95% CI (Wilson)", "NE ± SE", "ISR", "NE if stopped", "ISR if stopped", "no-stop", "n"]


def _row_cells(agg: Mapping[str, Any]) -> list[str]:
    if not agg.get("count"):
        return ["-"] * (len(TABLE_HEADER) - 1) + [str(agg.get("count", 0))]
    ns = agg.get("no_stop_rate")
    return [fmt_rate(agg["SR"]), fmt_ci(agg.get("SR_ci")), fmt_pm(agg["NE"], agg.get("NE_se")), fmt_rate(agg["ISR"]),
            fmt_m(agg.get("NE_stopped")), fmt_rate(agg.get("ISR_stopped")), "-" if ns is None else f"{ns:.0%}",
            str(agg["count"])]


def format_table(
    data: Sequence[EpisodeResult] | Mapping[str, Sequence[EpisodeResult]],
    by: str = "subtasks",
    method: str = "run",
) -> str:
    """A markdown table of the paper's breakdowns. ``data``: one run's results, or method name -> results.

    One row per group and method: SR (success rate, 0-1) with its Wilson 95 % interval, NE (metres) +- its standard
    error, ISR, NE and ISR over the episodes that stopped, the no-stop rate, n. ``by``: subtasks (paper tables 1
    and 3: low = 2 subtasks, high = >= 3), scene (table 5) or ground (table 4).
    """
    runs = {method: list(data)} if not isinstance(data, Mapping) else {m: list(r) for m, r in data.items()}
    tables = {m: breakdown(r, by) for m, r in runs.items()}
    title = {"subtasks": "Subtasks", "scene": "Scene", "ground": "Ground"}[by]
    groups: list[str] = []
    for t in tables.values():
        groups += [g for g in t if g not in groups]
    groups = [g for g in groups if g != "all"] + ["all"]
    rows = []
    for g in groups:
        for i, (m, t) in enumerate(tables.items()):
            agg = t.get(g) or aggregate([])
            name = _GROUP_TITLES.get(g, g.capitalize()) if i == 0 else ""
            rows.append([name, m, *_row_cells(agg)])
    return markdown_table([title, "Method", *TABLE_HEADER], rows)


def format_summary(summary: Mapping[str, Any]) -> str:
    """The one-paragraph headline of a rescored run (see ``tea.eval.results.rescore_run``)."""
    types = summary.get("types", {})
    lines = [
        f"protocol {summary.get('protocol', {}).get('name', '?')}: {summary.get('count', 0)} episodes scored"
        f" (valid_stop {types.get('valid_stop', 0)}, deviation {types.get('deviation', 0)},"
        f" no_stop {types.get('no_stop', 0)})",
        f"SR {fmt_rate(summary.get('SR'))} (95% CI {fmt_ci(summary.get('SR_ci'))}, Wilson)  "
        f"NE {fmt_pm(summary.get('NE'), summary.get('NE_se'))} (± SE)  ISR {fmt_rate(summary.get('ISR'))}"
        + ("  (means over the scored episodes only)" if summary.get("missing") or summary.get("errors") else ""),
    ]
    if summary.get("count") and summary.get("no_stop_rate") is not None:
        lines.append(f"over the {summary.get('stopped', 0)} episodes that stopped: NE {fmt_m(summary.get('NE_stopped'))}"
                     f"  ISR {fmt_rate(summary.get('ISR_stopped'))}; no-stop rate {summary['no_stop_rate']:.0%} "
                     "(the scorer gives a no-stop episode NE = 0)")
    for key, label in (("missing_ids", "missing predict.json"), ("unknown_ids", "not in the dataset, skipped")):
        ids = summary.get(key) or []
        if ids:
            shown = ", ".join(ids[:8]) + (f", ... (+{len(ids) - 8})" if len(ids) > 8 else "")
            lines.append(f"{label}: {len(ids)}: {shown}")
    errors = error_rows(summary.get("errors") or [])
    if errors:
        # rescoring records unreadable run files ("source"); a run records data / run / infrastructure errors
        kinds: dict[str, int] = {}
        for e in errors:
            k = e.kind or ("unreadable" if e.source else "error")
            kinds[k] = kinds.get(k, 0) + 1
        lines.append(f"errors: {len(errors)} (" + ", ".join(f"{k} {n}" for k, n in kinds.items()) + ")")
        lines += error_list_lines(errors)
    return "\n".join(lines)


def error_list_lines(errors: Sequence[Mapping[str, Any] | ErrorRecord], limit: int = 8) -> list[str]:
    """Recorded errors one indented line each, naming the file where one is known, then ``+N more``."""
    lines = [f"  {e.path or e.episode or '?'}: {e.reason}" for e in error_rows(errors[:limit])]
    if len(errors) > limit:
        lines.append(f"  +{len(errors) - limit} more (errors.json)")
    return lines
