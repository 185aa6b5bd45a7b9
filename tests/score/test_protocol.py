"""Hand-computed cases for every branch of the A2A protocol (SPEC section 3)."""

from __future__ import annotations

import json

import pytest

from tea.score import protocol as E
from tea.score.protocol import (
    A2A,
    A2A_V0,
    A2A_V1,
    OnlineVerdict,
    Protocol,
    aggregate,
    breakdown,
    evaluate_episode,
    find_stop,
    format_table,
    get_protocol,
    isr,
    prediction_right,
    label_action_at,
    nav_error,
)
from tea.core.types import EpisodeResult, EVALUATE_KEYS, Episode, LabelSpan

FWD, LEFT, RIGHT, STOP, WAIT = "[FORWARD]", "[LEFT ROTATE]", "[RIGHT ROTATE]", "[STOP]", "[WAIT]"

# The SPEC worked example: WAIT[0,1], FWD[1,8], LEFT[8,10], FWD[10,14], STOP[14,999], length 15 m.
WORKED = (
    LabelSpan(0.0, 1.0, WAIT),
    LabelSpan(1.0, 8.0, FWD),
    LabelSpan(8.0, 10.0, LEFT),
    LabelSpan(10.0, 14.0, FWD),
    LabelSpan(14.0, 999.0, STOP),
)


def episode(labels=WORKED, length=15.0, eid="farm_1", scene="farm", ground=None) -> Episode:
    return Episode(episode_id=eid, scene=scene, instruction="go", length=length, labels=tuple(labels), ground=ground)


def replay(labels, last_tick):
    """The label action at every tick 0..last_tick, WAIT -> the next segment's action."""
    out = {}
    for k in range(last_tick + 1):
        i = E._segment_index(labels, 200 * k)
        a = labels[i].action
        out[k] = labels[i + 1].action if a == WAIT else a
    return out


def no_stop_replay(labels):
    """The replay up to the last scanned tick, without its STOP: right everywhere, never stopping."""
    last = E.scan_end_tick(labels)
    out = replay(labels, last - 1)
    out[last] = FWD if labels[-2].action != FWD else LEFT
    return out


# --------------------------------------------------------------------------- prediction_right


class TestJudge:
    def test_plain_segments(self):
        assert prediction_right(WORKED, 5, FWD)  # 1.0 s: FORWARD
        assert not prediction_right(WORKED, 5, LEFT)
        assert prediction_right(WORKED, 45, LEFT)  # 9.0 s
        assert prediction_right(WORKED, 70, STOP)  # 14.0 s: the STOP segment
        assert not prediction_right(WORKED, 70, FWD)

    def test_segment_end_is_exclusive(self):
        assert label_action_at(WORKED, 40) == LEFT  # 8.0 s starts LEFT
        assert prediction_right(WORKED, 40, LEFT) and not prediction_right(WORKED, 40, FWD)
        assert prediction_right(WORKED, 39, FWD)

    def test_wait_accepts_either_neighbour(self):
        labels = (LabelSpan(0, 2, FWD), LabelSpan(2, 3, WAIT), LabelSpan(3, 5, LEFT), LabelSpan(5, 999, STOP))
        assert prediction_right(labels, 12, FWD)  # 2.4 s in WAIT: previous
        assert prediction_right(labels, 12, LEFT)  # next
        assert not prediction_right(labels, 12, RIGHT)
        assert not prediction_right(labels, 12, WAIT)  # neither neighbour is WAIT
        assert not prediction_right(labels, 12, None)  # null is wrong in a WAIT that is not first

    def test_first_wait_null_quirk(self):
        # Published quirk: a first-segment WAIT has previous action None, so null is right there.
        assert prediction_right(WORKED, 0, None)
        assert prediction_right(WORKED, 4, None)  # 0.8 s
        assert prediction_right(WORKED, 4, FWD)  # next action
        assert not prediction_right(WORKED, 4, STOP)
        assert not prediction_right(WORKED, 5, None)  # 1.0 s is FORWARD: null is wrong

    def test_null_wrong_elsewhere(self):
        assert not prediction_right(WORKED, 20, None)
        assert not prediction_right(WORKED, 70, None)

    def test_no_segment_is_wrong(self):
        labels = (LabelSpan(0.5, 3.0, FWD), LabelSpan(3.0, 999, STOP))
        assert not prediction_right(labels, 0, FWD)  # 0.0 s is before every segment
        assert not prediction_right(labels, 2, FWD)  # 0.4 s
        assert prediction_right(labels, 3, FWD)  # 0.6 s
        assert not prediction_right(WORKED, 999 * 5, STOP)  # 999 s: end is exclusive

    def test_float_safety_of_boundaries(self):
        # 0.1 + 0.2 = 0.30000000000000004 and 0.6 / 12.4 style values must behave as the decimals.
        labels = (LabelSpan(0.0, 0.1 + 0.2, FWD), LabelSpan(0.1 + 0.2, 3 * 0.2, LEFT),
                  LabelSpan(3 * 0.2, 12.4, RIGHT), LabelSpan(12.4, 999, STOP))
        assert 3 * 0.2 != 0.6
        assert prediction_right(labels, 1, FWD)  # 0.2 s
        assert prediction_right(labels, 2, LEFT)  # 0.4 s
        assert prediction_right(labels, 3, RIGHT)  # 0.6 s starts RIGHT although 3 * 0.2 > 0.6
        assert prediction_right(labels, 61, RIGHT)  # 12.2 s
        assert prediction_right(labels, 62, STOP)  # 12.4 s


# --------------------------------------------------------------------------- find_stop and NE


class TestWorkedExample:
    def test_valid_stop_at_12(self):
        preds = replay(WORKED, 59)
        preds[60] = STOP
        v = find_stop(WORKED, preds)
        assert (v.type, v.stop_t, v.scan_tick, v.stop_tick) == ("valid_stop", 12.0, 60, 60)
        r = evaluate_episode(episode(), preds)
        assert r.NE == 2.727 and r.SR == 0 and r.stop_t == 12.0
        assert nav_error(WORKED, 12.0, 15.0) == pytest.approx(2 / 11 * 15)

    def test_deviation_detected_at_13(self):
        # right up to 10.8 s (tick 54), wrong from 11.0 s: the window [9.0, 13.0] (ticks 45..65) holds
        # 10 right of 21 -> first below 0.5 at t = 13.0; at 12.8 it is 11 right of 21.
        preds = replay(WORKED, 72)
        for k in range(55, 73):
            preds[k] = RIGHT
        v = find_stop(WORKED, preds)
        assert (v.type, v.scan_tick, v.stop_tick, v.stop_t) == ("deviation", 65, 55, 11.0)
        assert (v.window_right, v.window_size) == (10, 21)
        r = evaluate_episode(episode(), preds)
        assert r.NE == 4.091 and r.SR == 0 and r.stop_t == 11.0 and r.type == "deviation"

    def test_stop_exactly_at_label_stop_time(self):
        preds = replay(WORKED, 69)
        preds[70] = STOP
        r = evaluate_episode(episode(), preds)
        assert (r.type, r.stop_t, r.NE, r.SR) == ("valid_stop", 14.0, 0.0, 1)


class TestScanBranches:
    def test_stop_before_scan_start_ignored(self):
        preds = no_stop_replay(WORKED)
        preds[9] = STOP  # 1.8 s: before 2.0, never counts (it is one wrong prediction among many)
        assert find_stop(WORKED, preds).type == "no_stop"
        preds[10] = STOP  # 2.0 s is the first scanned time
        v = find_stop(WORKED, preds)
        assert (v.type, v.stop_t) == ("valid_stop", 2.0)

    def test_stop_after_label_stop_ignored(self):
        preds = replay(WORKED, 70)
        preds[70] = FWD  # wrong (STOP segment) but alone in a window of right ones
        preds[71] = STOP  # 14.2 s > 14.0: not scanned
        assert find_stop(WORKED, preds).type == "no_stop"

    def test_off_grid_label_stop(self):
        labels = (LabelSpan(0, 13.9, FWD), LabelSpan(13.9, 999, STOP))
        assert E.scan_end_tick(labels) == 69  # 13.8 s is the last tick <= 13.9
        preds = replay(labels, 69)
        preds[70] = STOP  # 14.0 s > 13.9: ignored
        assert find_stop(labels, preds).type == "no_stop"
        preds[69] = STOP
        r = evaluate_episode(episode(labels, length=13.9), preds)
        assert (r.type, r.stop_t) == ("valid_stop", 13.8)
        assert r.NE == pytest.approx(0.1, abs=1e-9)  # 0.1 s of FORWARD left: 0.1 / 13.9 * 13.9

    def test_exactly_half_right_is_not_deviation(self):
        # Only ticks 9 (right) and 10 (wrong) predicted: 1 of 2 right is not < 0.5, until tick 9 leaves
        # the window: at t = 6.0 (tick 30) the window [2.0, 6.0] holds only the wrong tick 10.
        preds = {9: FWD, 10: LEFT}
        v = find_stop(WORKED, preds)
        assert (v.type, v.scan_tick, v.stop_t) == ("deviation", 30, 4.0)
        assert (v.window_right, v.window_size) == (0, 1)

    def test_window_lower_bound_inclusive(self):
        preds = {9: FWD, 10: LEFT, 11: LEFT}  # 1 right of 3 -> deviation at once (t = 2.2)
        v = find_stop(WORKED, preds)
        assert (v.type, v.scan_tick) == ("deviation", 11)
        preds = {0: FWD, 1: FWD, 10: LEFT}
        # t = 4.0: window [0, 4.0] still holds tick 0 -> 2 right of 3; 4.2 drops tick 0 -> 1 of 2 (not < 0.5);
        # 4.4 drops tick 1 -> 0 of 1: deviation, stop_t = 2.4
        v = find_stop(WORKED, preds)
        assert (v.type, v.scan_tick, v.stop_t) == ("deviation", 22, 2.4)

    def test_empty_windows_are_not_deviations(self):
        assert find_stop(WORKED, {}) == E.NO_STOP
        # a burst of wrong predictions is forgotten once it leaves the window; empty windows pass
        preds = {0: FWD, 1: FWD, 2: FWD}
        assert find_stop(WORKED, preds).type == "no_stop"

    def test_deviation_at_t_minus_2(self):
        preds = {k: RIGHT for k in range(0, 11)}  # all wrong: deviation at the first scan, t = 2.0
        v = find_stop(WORKED, preds)
        assert (v.type, v.scan_tick, v.stop_t, v.stop_tick) == ("deviation", 10, 0.0, 0)
        assert evaluate_episode(episode(), preds).NE == 15.0

    def test_label_stop_before_scan_start(self):
        labels = (LabelSpan(0, 1.5, FWD), LabelSpan(1.5, 999, STOP))
        assert find_stop(labels, {k: STOP for k in range(20)}).type == "no_stop"


class TestNavError:
    def test_no_stop(self):
        r = evaluate_episode(episode(), no_stop_replay(WORKED), n_subtasks=3)
        assert (r.type, r.SR, r.NE, r.stop_t, r.ISR) == ("no_stop", 0, 0.0, 14.0, (2, 3))

    @pytest.mark.parametrize("length", [0.0, -1.0])
    def test_unknown_length_uses_speed(self, length):
        assert nav_error(WORKED, 12.0, length) == pytest.approx(2.6)
        preds = replay(WORKED, 59)
        preds[60] = STOP
        r = evaluate_episode(episode(length=length), preds)
        assert (r.NE, r.SR, r.path_length) == (2.6, 0, length)
        preds[60], preds[65] = FWD, STOP  # 13.0 s: 1 s of FORWARD left -> 1.3 m < 2 m
        r = evaluate_episode(episode(length=length), preds)
        assert (r.NE, r.SR) == (1.3, 1)

    def test_t2_zero(self):
        labels = (LabelSpan(0, 1, WAIT), LabelSpan(1, 5, LEFT), LabelSpan(5, 999, STOP))
        assert nav_error(labels, 3.0, 10.0) == 0.0
        assert nav_error(labels, 3.0, 0.0) == 0.0
        preds = {k: LEFT for k in range(15)}
        preds[15] = STOP
        r = evaluate_episode(episode(labels, length=10.0), preds)
        assert (r.type, r.NE, r.SR) == ("valid_stop", 0.0, 1)

    def test_sr_uses_unrounded_ne(self):
        # NE = 1.9996 rounds to 2.0 but is < 2.0: success (as published: round after the SR test)
        labels = (LabelSpan(0, 10, FWD), LabelSpan(10, 999, STOP))
        preds = replay(labels, 39)
        preds[40] = STOP  # 2 s of 10 s left -> 0.2 * length
        r = evaluate_episode(episode(labels, length=9.998), preds)
        assert r.SR == 1 and r.NE == 2.0

    def test_forward_ms(self):
        assert E.forward_ms(WORKED, 0, 14000) == 11000
        assert E.forward_ms(WORKED, 12000, 14000) == 2000
        assert E.forward_ms(WORKED, -2000, 14000) == 11000


# --------------------------------------------------------------------------- ISR


class TestISR:
    LOG = [(10, ["doing", "pending", "pending"]), (30, ["done", "doing", "pending"]),
           (50, ["done", "done", "doing"]), (50, ["done", "done", "done"])]

    def test_latest_at_or_before_stop(self):
        assert isr(self.LOG, 9.0, 3, "valid_stop", False) == (1, 3)  # tick 30 (6.0 s) is latest <= 9.0
        assert isr(self.LOG, 6.0, 3, "valid_stop", False) == (1, 3)  # inclusive
        assert isr(self.LOG, 5.8, 3, "deviation", False) == (0, 3)
        assert isr(self.LOG, 10.0, 3, "deviation", False) == (2, 3)  # first of the two tick-50 entries

    def test_nothing_logged(self):
        assert isr(self.LOG, 1.0, 3, "valid_stop", False) == (0, 3)
        assert isr(None, 10.0, 3, "valid_stop", False) == (0, 3)
        assert isr([], 10.0, 3, "deviation", False) == (0, 3)

    def test_overrides(self):
        assert isr(self.LOG, 1.0, 3, "no_stop", False) == (2, 3)
        assert isr(None, 1.0, 3, "valid_stop", True) == (3, 3)
        assert isr(None, None, 0, "no_stop", False) == (0, 0)

    def test_through_evaluate_episode(self):
        preds = replay(WORKED, 59)
        preds[60] = STOP
        r = evaluate_episode(episode(), preds, self.LOG, n_subtasks=3)
        assert r.ISR == (2, 3)  # SR = 0, stop at 12.0 -> the first tick-50 entry
        r = evaluate_episode(episode(), preds, self.LOG)  # no STL: total from the log
        assert r.ISR == (2, 3) and r.n_subtasks is None
        preds[60], preds[70] = FWD, STOP
        assert evaluate_episode(episode(), preds, self.LOG, n_subtasks=4).ISR == (4, 4)


# --------------------------------------------------------------------------- protocols


class TestProtocols:
    def test_registry(self):
        assert set(E.PROTOCOLS) == {"a2a", "a2a_v0", "a2a_v1"}
        assert get_protocol("a2a") is A2A and get_protocol(A2A_V0) is A2A_V0
        assert (A2A.delta_s, A2A.accuracy, A2A.success_m, A2A.speed_mps, A2A.scan_start_s) == (4.0, 0.5, 2.0, 1.3, 2.0)
        with pytest.raises(ValueError, match="a2a, a2a_v0, a2a_v1"):
            get_protocol("nope")

    def test_off_grid_rejected(self):
        with pytest.raises(ValueError, match="grid"):
            Protocol("x", delta_s=4.1)
        with pytest.raises(ValueError, match="window_rule"):
            Protocol("x", window_rule="majority")

    def test_v1_scans_from_4(self):
        preds = no_stop_replay(WORKED)
        preds[15] = STOP  # 3.0 s
        assert find_stop(WORKED, preds, A2A).stop_t == 3.0
        assert find_stop(WORKED, preds, A2A_V1).type == "no_stop"
        preds[20] = STOP
        assert find_stop(WORKED, preds, A2A_V1).stop_t == 4.0

    def test_v0(self):
        preds = replay(WORKED, 72)
        preds[0] = STOP  # scanned from 0: a STOP at 0.0 counts
        v = find_stop(WORKED, preds, A2A_V0)
        assert (v.type, v.stop_t) == ("valid_stop", 0.0)
        # all-wrong rule over a 2 s window: wrong runs of 10 ticks around one right tick (10.0 s) leave a
        # right prediction in every 11-tick window (no deviation in v0) but a 4 s window of 21 ticks is
        # mostly wrong at t = 10.2 (10 right of 21: a2a deviation)
        preds = no_stop_replay(WORKED)
        for k in list(range(40, 50)) + list(range(51, 61)):
            preds[k] = RIGHT
        assert find_stop(WORKED, preds, A2A_V0).type == "no_stop"
        v = find_stop(WORKED, preds, A2A)
        assert (v.type, v.scan_tick) == ("deviation", 51)
        preds = no_stop_replay(WORKED)
        for k in range(39, 51):
            preds[k] = RIGHT  # 7.8 .. 10.0 s all wrong: the window [7.8, 9.8] at t = 9.8 has no right one
        v = find_stop(WORKED, preds, A2A_V0)
        assert (v.type, v.scan_tick, v.stop_t) == ("deviation", 49, 7.8)
        # 3 m success threshold
        preds = replay(WORKED, 59)
        preds[60] = STOP
        assert evaluate_episode(episode(), preds, protocol=A2A_V0).SR == 1  # NE 2.727 < 3

    def test_v0_empty_window_deviates(self):
        v = find_stop(WORKED, {}, A2A_V0)
        assert (v.type, v.scan_tick, v.stop_t) == ("deviation", 0, -2.0)
        r = evaluate_episode(episode(), {}, protocol=A2A_V0, n_subtasks=2)
        assert (r.NE, r.SR, r.ISR, r.stop_t) == (15.0, 0, (0, 2), -2.0)
        assert prediction_right(WORKED, 0, None)  # the first-WAIT quirk: null at 0.0 is right ...
        # ... until the last null (tick 4) leaves the 2 s window: at t = 3.0 it is empty
        assert find_stop(WORKED, {k: None for k in range(5)}, A2A_V0).scan_tick == 15


# --------------------------------------------------------------------------- online verdict


class TestOnline:
    def feed(self, ov, preds):
        for k in sorted(preds):
            if ov.observe(k, preds[k]):
                return k
        return None

    def test_horizon(self):
        ov = OnlineVerdict(episode())
        assert (ov.scan_start_tick, ov.scan_end_tick, ov.horizon_tick) == (10, 70, 72)
        labels = (LabelSpan(0, 13.9, FWD), LabelSpan(13.9, 999, STOP))
        assert OnlineVerdict(labels).horizon_tick == 71  # 14.3 s -> 14.2

    def test_fixed_at_valid_stop(self):
        preds = replay(WORKED, 72)
        preds[60] = STOP
        ov = OnlineVerdict(episode())
        assert self.feed(ov, preds) == 60 and ov.reason == "decided"
        assert ov.verdict == find_stop(WORKED, preds)

    def test_fixed_at_deviation_scan_tick(self):
        preds = replay(WORKED, 72)
        for k in range(55, 73):
            preds[k] = RIGHT
        ov = OnlineVerdict(WORKED)
        assert self.feed(ov, preds) == 65
        assert ov.verdict.stop_t == 11.0

    def test_fixed_at_scan_end(self):
        ov = OnlineVerdict(WORKED)
        assert self.feed(ov, no_stop_replay(WORKED)) == 70
        assert ov.verdict == E.NO_STOP and ov.reason == "scan_end"
        assert replay(WORKED, 70)[70] == STOP  # (the plain replay would stop at 14.0)

    def test_max_stops_then_later_deviation(self):
        # three early STOPs (before the scan start) end the reference loop; the scan still runs on
        preds = {0: None, 1: STOP, 2: STOP, 3: STOP, 4: FWD}
        ov = OnlineVerdict(WORKED)
        assert self.feed(ov, preds) == 3 and ov.reason == "max_stops"
        truncated = {k: preds[k] for k in range(4)}
        assert ov.verdict == find_stop(WORKED, truncated)
        assert ov.verdict.type == "deviation" and ov.verdict.scan_tick == 10  # 1 right (null at 0) of 4
        assert ov.observe(4, FWD) and 4 not in ov.predictions  # ignored once fixed
        assert OnlineVerdict(WORKED, max_stops=None).observe(3, STOP) is False

    def test_provisional_verdict_and_order(self):
        ov = OnlineVerdict(WORKED)
        ov.observe(0, RIGHT)
        assert not ov.fixed
        assert ov.verdict == find_stop(WORKED, {0: RIGHT})
        with pytest.raises(ValueError, match="increase"):
            ov.observe(0, FWD)

    def test_nothing_to_scan(self):
        labels = (LabelSpan(0, 1.5, FWD), LabelSpan(1.5, 999, STOP))
        ov = OnlineVerdict(labels)
        assert ov.fixed and ov.verdict.type == "no_stop"


# --------------------------------------------------------------------------- results, aggregation, tables


def result(eid, sr, ne, isr_=(0, 2), typ="valid_stop", n=2, ground=None):
    return EpisodeResult(eid, sr, ne, isr_, 5.0, typ, 10.0, 8.0, scene=eid.rsplit("_", 1)[0], ground=ground,
                         n_subtasks=n)


class TestAggregate:
    def test_to_json_keys(self):
        preds = replay(WORKED, 59)
        preds[60] = STOP
        d = evaluate_episode(episode(), preds, n_subtasks=3).to_json()
        assert list(d) == list(EVALUATE_KEYS)
        assert d == {"episode_id": "farm_1", "SR": 0, "NE": 2.727, "ISR": [0, 3], "stop_t": 12.0,
                     "type": "valid_stop", "path_length": 15.0, "label_stop_time": 14.0}
        json.dumps(d)
        back = EpisodeResult.from_json(d, n_subtasks=3)
        assert back.to_json() == d and back.scene == "farm"

    def test_aggregate(self):
        rs = [result("farm_1", 1, 1.0, (2, 2)), result("farm_2", 0, 3.0, (1, 3), n=3),
              result("forest_1", 0, 0.0, (1, 2), "no_stop")]
        a = aggregate(rs)
        assert a["count"] == 3 and a["SR"] == pytest.approx(1 / 3) and a["NE"] == pytest.approx(4 / 3)
        assert a["ISR"] == pytest.approx(4 / 7)
        assert a["types"] == {"valid_stop": 2, "deviation": 0, "no_stop": 1}
        empty = aggregate([])
        assert empty["count"] == 0 and empty["SR"] is None and empty["ISR"] is None

    def test_breakdowns(self):
        rs = [result("farm_1", 1, 1.0, n=2, ground="dirt"), result("village_1", 0, 3.0, n=3),
              result("forest_1", 0, 2.0, n=5, ground="meadow"), result("farm_3", 1, 0.0, n=None)]
        b = breakdown(rs, "subtasks")
        assert list(b) == ["low", "high", "other", "all"]
        assert (b["low"]["count"], b["high"]["count"], b["other"]["count"], b["all"]["count"]) == (1, 2, 1, 4)
        assert b["high"]["NE"] == 2.5
        s = breakdown(rs, "scene")
        assert list(s) == ["farm", "greenhouse", "forest", "mountain", "garden", "village", "all"]
        assert s["farm"]["count"] == 2 and s["greenhouse"]["count"] == 0 and s["greenhouse"]["SR"] is None
        g = breakdown(rs, "ground")
        assert list(g) == ["paved_road", "dirt", "meadow", "sparse_plant", "unknown", "all"]
        with pytest.raises(ValueError):
            breakdown(rs, "weather")

    def test_tables(self):
        rs = [result("farm_1", 1, 1.0, n=2), result("farm_2", 0, 3.0, n=3)]
        t = format_table(rs, "subtasks", method="TEA-AgriVLN")
        assert "low (2 subtasks)" in t and "high (>=3)" in t
        rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]] for line in t.splitlines()[2:]}
        assert rows["low (2 subtasks)"][:4] == ["TEA-AgriVLN", "1.00", "[0.207, 1.00]", "1.00 m"]  # n = 1: no SE
        assert rows["high (>=3)"][:4] == ["TEA-AgriVLN", "0.00", "[0.00, 0.793]", "3.00 m"]
        assert rows["all"][1:4] == ["0.500", "[0.0945, 0.905]", "2.00 ± 1.00 m"] and rows["all"][-1] == "2"
        assert "SR 95% CI (Wilson)" in t.splitlines()[0] and "NE ± SE" in t.splitlines()[0]
        t2 = format_table({"Ours": rs, "w/o TEA": rs[:1]}, "scene")
        lines = t2.splitlines()
        assert lines[0].split("|")[1].strip() == "Scene"
        assert any(line.startswith("| Farm") and "Ours" in line for line in lines)
        assert any("w/o TEA" in line for line in lines)
        assert "Sparse Plant" in format_table(rs, "ground")


def test_import_is_light():
    import subprocess
    import sys

    # CPU time, not wall time: on a loaded box the wall time of an import is the box's, not the import's
    code = ("import sys, time; t = time.process_time(); import tea.score.protocol; print(time.process_time() - t); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'cv2', 'transformers') "
            "or (m.startswith('tea.') and m.split('.')[1] not in ('core', 'score'))))")
    cpu, mods = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                               check=True).stdout.strip().split("\n")
    assert mods == "[]"  # no heavy library, and nothing of tea above tea.core
    assert float(cpu) < 2.0
