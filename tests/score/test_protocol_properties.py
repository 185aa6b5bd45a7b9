"""Property tests of the A2A protocol over random label timelines and predictions.

The replay. "Replaying the labels" means predicting, at each tick k, the label action that holds at
t = 0.2 k (a WAIT -> the next segment's action, which ``prediction_right`` accepts). The label stop time T is a
hand-annotated float, usually off the 0.2 s grid; the scan only looks at ticks <= T, and a plain replay
would predict its first STOP at the first tick >= T, which is *after* T whenever T is off the grid: that
replay ends ``no_stop``. The right replay therefore predicts STOP at K = the last tick <= T
(``ticks_until(T)``), the last scanned tick. Every earlier prediction is right, so no window deviates and
the verdict is ``valid_stop`` at K (or earlier, when a WAIT just before the STOP segment makes the
replay predict STOP inside that WAIT, which leaves no FORWARD time either). The NE left is the FORWARD
label time in [0.2 K, T]: exactly 0 when T is on the grid (then SR = 1), otherwise less than one step of
FORWARD, the smallest NE any agent can get on the 0.2 s clock.
"""

from __future__ import annotations

from fractions import Fraction

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tea.score import protocol as E
from tea.score.protocol import OnlineVerdict, evaluate_episode, evaluate_verdict, find_stop, prediction_right
from tea.core.types import Episode, LabelSpan, STEP_MS, ticks_until

FWD, LEFT, RIGHT, STOP, WAIT = "[FORWARD]", "[LEFT ROTATE]", "[RIGHT ROTATE]", "[STOP]", "[WAIT]"
SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
PROTOCOLS = list(E.PROTOCOLS.values())


# --------------------------------------------------------------------------- strategies


@st.composite
def timelines(draw, on_grid: bool | None = None, min_stop_ms: int = 0):
    """Contiguous label segments ending with [STOP, 999]; times in ms, written as 3-decimal floats."""
    n = draw(st.integers(1, 8))
    grid = draw(st.booleans()) if on_grid is None else on_grid
    unit = STEP_MS if grid else 1
    actions = draw(st.lists(st.sampled_from([FWD, FWD, LEFT, RIGHT, WAIT]), min_size=n, max_size=n))
    durations = draw(st.lists(st.integers(1, 6000 // unit), min_size=n, max_size=n))
    durations = [d * unit for d in durations]
    total = sum(durations)
    if total < min_stop_ms:  # stretch the first segment so the label stop is late enough
        durations[0] += -(-(min_stop_ms - total) // unit) * unit
    spans, t = [], 0
    for a, d in zip(actions, durations):
        spans.append(LabelSpan(t / 1000, (t + d) / 1000, a))
        t += d
    spans.append(LabelSpan(t / 1000, 999.0, STOP))
    return tuple(spans)


def episode(labels, length) -> Episode:
    return Episode("farm_1", "farm", "go", float(length), tuple(labels))


lengths = st.one_of(st.just(0.0), st.just(-1.0), st.floats(0.5, 60.0, allow_nan=False))
actions = st.sampled_from([FWD, LEFT, RIGHT, STOP, None, "[WAIT]", "garbage"])


# --------------------------------------------------------------------------- the replay


def replay(labels):
    """Predictions of the replay described in the module docstring: ticks 0 .. K, STOP at K."""
    last = E.scan_end_tick(labels)
    out = {}
    for k in range(last):
        i = E._segment_index(labels, STEP_MS * k)
        out[k] = labels[i + 1].action if labels[i].action == WAIT else labels[i].action
    out[last] = STOP
    return out


@SETTINGS
@given(timelines(min_stop_ms=2000), lengths)
def test_replay_is_a_valid_stop_with_minimal_ne(labels, length):
    ep = episode(labels, length)
    preds = replay(labels)
    assert all(prediction_right(labels, k, a) for k, a in preds.items() if k < E.scan_end_tick(labels))
    r = evaluate_episode(ep, preds)
    assert r.type == "valid_stop"
    stop_ms = labels[-1].start_ms
    left = E.forward_ms(labels, STEP_MS * r.scan_tick, stop_ms)
    assert left < STEP_MS
    assert r.NE == round(E.nav_error(labels, r.stop_t, length), 3)
    if stop_ms % STEP_MS == 0:  # label stop on the grid: a perfect replay
        assert r.stop_t == labels[-1].start or left == 0
        assert r.NE == 0.0 and r.SR == 1


@SETTINGS
@given(timelines(on_grid=True, min_stop_ms=2000), lengths, st.integers(1, 6))
def test_on_grid_replay_scores_perfectly(labels, length, n_subtasks):
    r = evaluate_episode(episode(labels, length), replay(labels), n_subtasks=n_subtasks)
    assert (r.type, r.NE, r.SR, r.ISR) == ("valid_stop", 0.0, 1, (n_subtasks, n_subtasks))


@SETTINGS
@given(timelines(on_grid=False, min_stop_ms=2000))
def test_plain_label_replay_misses_off_grid_stops(labels):
    """The naive replay (STOP at the first tick >= T) never stops in time when T is off the grid."""
    stop_ms = labels[-1].start_ms
    if stop_ms % STEP_MS == 0:
        return
    preds = replay(labels)
    preds[max(preds)] = E.label_action_at(labels, max(preds))  # the label action, not STOP
    preds[max(preds) + 1] = STOP  # first tick after T
    v = find_stop(labels, preds)
    assert v.type != "valid_stop" or v.scan_tick < E.scan_end_tick(labels)


# --------------------------------------------------------------------------- an independent oracle


def oracle(labels, preds, protocol):
    """SPEC section 3 step 2, written again in exact rational seconds (no ticks, no ms)."""
    q = lambda x: Fraction(round(x * 1000), 1000)  # noqa: E731  (labels compare rounded to 3 decimals)
    segs = [(q(s.start), q(s.end), s.action) for s in labels]

    def right(t, a):
        for i, (s, e, act) in enumerate(segs):
            if s <= t < e:
                if act == WAIT:
                    prev = segs[i - 1][2] if i > 0 else None
                    nxt = segs[i + 1][2] if i + 1 < len(segs) else object()
                    return a == prev or a == nxt
                return a == act
        return False

    timed = {Fraction(k, 5): a for k, a in preds.items()}
    delta, stop_label = Fraction(protocol.delta_s).limit_denominator(10), segs[-1][0]
    t = Fraction(protocol.scan_start_s).limit_denominator(10)
    while t <= stop_label:
        if timed.get(t, None) == STOP and t in timed:
            return "valid_stop", t
        window = [right(s, a) for s, a in timed.items() if max(Fraction(0), t - delta) <= s <= t]
        if window:
            frac = Fraction(sum(window), len(window))
            bad = sum(window) == 0 if protocol.window_rule == "all_wrong" else frac < Fraction(protocol.accuracy)
        else:
            bad = protocol.empty_window_deviates
        if bad:
            return "deviation", t - Fraction(protocol.deviation_offset_s).limit_denominator(10)
        t += Fraction(1, 5)
    return "no_stop", None


@st.composite
def prediction_maps(draw, labels):
    horizon = E.horizon_tick(labels) + 3
    ticks = draw(st.sets(st.integers(0, horizon), max_size=horizon + 1))
    mostly = draw(st.sampled_from(["label", "random"]))
    out = {}
    for k in sorted(ticks):
        if mostly == "label" and draw(st.integers(0, 3)):
            out[k] = E.label_action_at(labels, k)
        else:
            out[k] = draw(actions)
    return out


@SETTINGS
@given(st.data(), timelines(), lengths, st.sampled_from(PROTOCOLS))
def test_find_stop_matches_oracle_and_invariants(data, labels, length, protocol):
    preds = data.draw(prediction_maps(labels))
    v = find_stop(labels, preds, protocol)
    typ, t = oracle(labels, preds, protocol)
    assert v.type == typ
    if typ != "no_stop":
        assert Fraction(v.stop_tick, 5) == t and v.stop_t == float(t)
        assert protocol.scan_start_tick <= v.scan_tick <= ticks_until(labels[-1].start)
    if typ == "valid_stop":
        assert preds[v.scan_tick] == STOP and v.stop_tick == v.scan_tick
    if typ == "deviation":
        assert v.stop_tick == v.scan_tick - protocol.deviation_offset_ticks

    states = [(k, data.draw(st.lists(st.sampled_from(["pending", "doing", "done"]), min_size=3, max_size=3)))
              for k in sorted(data.draw(st.sets(st.integers(0, 80), max_size=10)))]
    r = evaluate_episode(episode(labels, length), preds, states, n_subtasks=3, protocol=protocol)
    t2 = E.forward_ms(labels, 0, labels[-1].start_ms) / 1000
    assert r.NE >= 0
    if length > 0:
        assert r.NE <= length + 5e-4  # 3-decimal rounding
    else:
        assert r.NE <= t2 * protocol.speed_mps + 5e-4
    if r.type == "no_stop":
        assert (r.NE, r.SR, r.stop_t, r.ISR) == (0.0, 0, labels[-1].start, (2, 3))
    else:
        assert r.SR == int(E.nav_error(labels, r.stop_t, length, protocol) < protocol.success_m)
        assert r.stop_t <= labels[-1].start
    assert 0 <= r.ISR[0] <= r.ISR[1] == 3
    if r.SR:
        assert r.ISR == (3, 3)


# --------------------------------------------------------------------------- online == reference loop


def reference_loop(actions_at, last_tick, max_stops=3):
    """The published loop: query every tick 0 .. last_tick, stop after the max_stops-th STOP (inclusive)."""
    preds, stops = {}, 0
    for k in range(last_tick + 1):
        if k not in actions_at:
            continue
        preds[k] = actions_at[k]
        stops += preds[k] == STOP
        if stops >= max_stops:
            break
    return preds


@SETTINGS
@given(st.data(), timelines(), lengths, st.sampled_from(PROTOCOLS), st.sampled_from([3, 1, None]))
def test_online_verdict_equals_full_reference_loop(data, labels, length, protocol, max_stops):
    ep = episode(labels, length)
    horizon = E.horizon_tick(labels, protocol)
    actions_at = data.draw(prediction_maps(labels))
    every_tick = data.draw(st.booleans())
    if every_tick:  # the real loop queries every tick
        actions_at = {k: actions_at.get(k, data.draw(actions)) for k in range(horizon + 1)}
    states_at = {k: data.draw(st.lists(st.sampled_from(["pending", "doing", "done"]), min_size=2, max_size=2))
                 for k in actions_at}

    ref_preds = reference_loop(actions_at, horizon, max_stops or 10**9)
    ref_log = [(k, states_at[k]) for k in sorted(ref_preds)]
    ref = evaluate_episode(ep, ref_preds, ref_log, n_subtasks=2, protocol=protocol)

    ov = OnlineVerdict(ep, protocol, max_stops=max_stops)
    assert ov.horizon_tick == horizon
    online_preds, online_log = {}, []
    if not ov.fixed:
        for k in sorted(actions_at):
            if k > horizon:
                break
            online_preds[k] = actions_at[k]
            online_log.append((k, states_at[k]))
            if ov.observe(k, actions_at[k]):
                break
    assert len(online_preds) <= len(ref_preds)
    assert ov.verdict == find_stop(labels, ref_preds, protocol)
    assert find_stop(labels, online_preds, protocol) == ov.verdict
    online = evaluate_episode(ep, online_preds, online_log, n_subtasks=2, protocol=protocol)
    assert online == ref
    assert evaluate_verdict(ep, ov.verdict, online_log, 2, protocol) == ref
    if every_tick:
        assert ov.fixed  # the scan end (<= horizon) is always reached


@SETTINGS
@given(timelines(), st.sampled_from(PROTOCOLS))
def test_online_fixes_no_later_than_scan_end(labels, protocol):
    ov = OnlineVerdict(labels, protocol)
    for k in range(E.horizon_tick(labels, protocol) + 1):
        if ov.observe(k, E.label_action_at(labels, k)):
            break
    assert ov.fixed
    assert ov.last_tick is None or ov.last_tick <= max(E.scan_end_tick(labels), 0)
