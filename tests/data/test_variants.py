"""What other groups publish in A2A's format: read with one warning per kind, scored as the published scorer scores
it; one verdict from the validator and the run (frames checked at load, other frame sizes resized)."""

from __future__ import annotations

import json
import logging
import random
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from tea.core.types import LabelSpan
from tea.data import a2a, validate as V
from tea.data.a2a import load_dataset
from tea.data.writer import write_episode
from tea.score.protocol import evaluate_episode
from tea.runtime.runner import Runner
from tests.conftest import blank_frames, compose_run_cfg

FWD, LEFT, STOP, WAIT = "[FORWARD]", "[LEFT ROTATE]", "[STOP]", "[WAIT]"


# --------------------------------------------------------------------------- the published scoring rule, written apart


def _ms(t: float) -> int:
    return int(round(t * 1000))


def published_score(segments: list[dict], preds: dict[float, str | None], length: float) -> tuple[int, float]:
    """(SR, NE) as the published scorer computes them (SPEC 3), from label.json's segments as written and the
    predictions {seconds: action}: the segment holding t is the first with start <= t < end (none: wrong, so a
    prediction at or past the end of a finite last segment is wrong); the scan runs t = 2.0, 2.2, ... up to the
    label stop; STOP there: valid stop; else a 4 s window judged right less than half the time: stopped at t - 2."""
    spans = [(_ms(s["time_range"][0]), _ms(s["time_range"][1]), s["action"]) for s in segments]
    at = {_ms(t): a for t, a in preds.items()}

    def right(ms: int, action) -> bool:
        for i, (a, b, lab) in enumerate(spans):
            if a <= ms < b:
                if lab == WAIT:
                    prev = spans[i - 1][2] if i > 0 else None
                    return action == prev or (i + 1 < len(spans) and action == spans[i + 1][2])
                return action == lab
        return False

    label_stop = spans[-1][0]
    stop_ms = None
    for t in range(2000, label_stop + 1, 200):
        if at.get(t) == STOP:
            stop_ms = t
            break
        window = [right(x, a) for x, a in at.items() if max(0, t - 4000) <= x <= t]
        if window and sum(window) / len(window) < 0.5:
            stop_ms = t - 2000
            break
    if stop_ms is None:
        return 0, 0.0

    def fwd(lo: int, hi: int) -> int:
        return sum(max(0, min(b, hi) - max(a, lo)) for a, b, lab in spans if lab == FWD)

    t1 = fwd(stop_ms, label_stop)
    if length > 0:
        t2 = fwd(0, label_stop)
        ne = t1 / t2 * length if t2 else 0.0
    else:
        ne = t1 / 1000 * 1.3
    return int(ne < 2.0), round(ne, 3)


def _read_predict(path: Path) -> dict[float, str | None]:
    out = {}
    for rec in json.loads(path.read_text()):
        s, d = rec["time"].split("'")
        out[int(s) + int(d) / 10] = rec["action"]
    return out


# --------------------------------------------------------------------------- episodes in each variant

LABELS = [{"time_range": [0.0, 0.6], "action": WAIT}, {"time_range": [0.6, 2.4], "action": FWD},
          {"time_range": [2.4, 3.0], "action": LEFT}, {"time_range": [3.0, 4.6], "action": FWD}]


def _episode(root: Path, name: str, stop_end: float = 999.0, info_id: bool = True, last_tick: int = 28,
             frames: dict | None = None) -> Path:
    segs = LABELS + [{"time_range": [4.6, stop_end], "action": STOP}]
    labels = [LabelSpan(s["time_range"][0], s["time_range"][1], s["action"]) for s in segs]
    ep = write_episode(root, name, "Follow the furrow, turn left and stop at the post.", 7.5, labels,
                       frames=frames if frames is not None else blank_frames(last_tick))
    if not info_id:
        info = json.loads((ep / "info.json").read_text())
        del info["episode_id"]
        (ep / "info.json").write_text(json.dumps(info))
    (ep / "label.json").write_text(json.dumps(segs))  # as published: 999 or a finite end, written as is
    return ep


@pytest.fixture(scope="module")
def published(tmp_path_factory) -> Path:
    """Five episodes as another group publishes them: A2A's own, no episode_id, finite STOP ends (one ending 0.2 s
    after the label stop, before any later STOP of the agent), places outside the six scenes, stray files."""
    root = tmp_path_factory.mktemp("published")
    _episode(root, "farm_1")
    _episode(root, "farm_2", stop_end=17.0, info_id=False)
    _episode(root, "demo_1", stop_end=4.8, info_id=False)  # the STOP segment ends before the agent's later STOPs
    _episode(root, "farmB_3", stop_end=5.0)
    _episode(root, "garden_2", stop_end=999.0, info_id=False)
    (root / "demo_1" / "frames" / "Thumbs.db").write_bytes(b"x")
    (root / "README.md").write_text("published with the AgriVLN fork")
    return root


def test_validator_accepts_the_variants_with_one_warning_per_kind(published, capsys):
    assert V.main([str(published), "--no-frames"]) == 0
    out = capsys.readouterr().out.splitlines()
    warn = [line for line in out if line.startswith("warning:") or ": warning: " in line]
    assert warn == [
        f"warning: {a2a.W_NO_ID}: 3 episode(s): farm_2, garden_2, demo_1",
        f"warning: {a2a.W_FINITE_STOP}: 3 episode(s): farm_2, demo_1, farmB_3",
        f"warning: {a2a.W_PLACE}: 2 episode(s): demo_1, farmB_3",
        f"warning: {a2a.W_IGNORED}: 1 episode(s): demo_1",
    ]
    assert out[-1].startswith("5 episodes, 0 with problems")
    # strict: today's refusals (A2A's own format), and the validator's defaults are the run's
    assert V.main([str(published), "--no-frames", "--strict"]) == 1
    strict = capsys.readouterr().out
    assert "missing required key 'episode_id'" in strict and "expected 999" in strict and "unknown scene 'demo'" in strict
    assert load_dataset(published, strict=True).ids == ["farm_1"]
    assert load_dataset(published).ids == ["farm_1", "farm_2", "garden_2", "demo_1", "farmB_3"]  # others after the six


def test_run_scores_the_variants_as_the_published_scorer(published, tmp_path, caplog):
    out = tmp_path / "run"
    with caplog.at_level(logging.WARNING, logger="tea"):
        s = Runner(compose_run_cfg(published, out, "experiment=random", "seed=3", "mode=reference",
                                   name="variants")).run()
    assert s["count"] == 5 and not s["errors"] and not s["skipped"]
    kinds = [r.getMessage() for r in caplog.records if r.getMessage().startswith("warning: ")]
    assert len(kinds) == 4 and any("farm_2, garden_2, demo_1" in k for k in kinds)  # one line per kind
    assert list(s["breakdown"]["scene"])[-3:] == ["demo", "farmB", "all"]  # own groups, after the six
    assert s["breakdown"]["scene"]["demo"]["count"] == 1
    from tea.report.figures import group_figure
    from tea.report.tables import build, load_runs

    runs = load_runs([out])
    (table,) = [t for t in build(runs) if t.name == "scene"]
    assert list(dict.fromkeys(r[0] for r in table.rows))[-3:] == ["Village", "demo", "farmB"]
    (png,) = [p for p in group_figure(runs, "scene", tmp_path / "fig") if p.suffix == ".png"]
    assert png.stat().st_size > 10_000
    for eid in ("farm_1", "farm_2", "garden_2", "demo_1", "farmB_3"):
        preds = _read_predict(out / eid / "predict.json")
        segs = json.loads((published / eid / "label.json").read_text())
        ev = json.loads((out / eid / "evaluate.json").read_text())
        assert (ev["SR"], ev["NE"]) == published_score(segs, preds, 7.5), eid


@pytest.mark.parametrize("seed", range(40))
def test_finite_stop_scoring_equals_the_published_rule(published, seed):
    """Predictions the agents never make on their own: STOPs at, before and after the STOP segment's end."""
    rng = random.Random(seed)
    ds = {ep.episode_id: ep for ep in load_dataset(published, check_frames=False)}
    for eid in ("demo_1", "farmB_3", "farm_2", "farm_1"):
        ep = ds[eid]
        preds = {k: rng.choice([FWD, LEFT, STOP, None, FWD, FWD]) for k in range(0, 27)}
        if seed % 2:
            preds.update({k: STOP for k in range(24, 27)})  # the agent's STOP after the label stop and the end
        r = evaluate_episode(ep, preds)
        segs = json.loads((published / eid / "label.json").read_text())
        assert (r.SR, r.NE) == published_score(segs, {k / 5: a for k, a in preds.items()}, ep.length), (eid, seed)


# --------------------------------------------------------------------------- one verdict: frames checked at load


def test_a_missing_frame_before_the_label_stop_refuses_the_episode_for_every_agent(tmp_path):
    root = tmp_path / "split"
    for name in ("farm_1", "farm_2", "village_1"):
        _episode(root, name, frames=blank_frames(28))
    # a gap at 4.0 s, before the label stop (4.6 s): random agents often stop before it, TEA-AgriVLN reaches it
    (root / "farm_2" / "frames" / "frame_4'0.jpg").unlink()
    scored = {}
    for exp in ("tea_agrivln", "random", "oracle"):
        over = [f"experiment={exp}", "segmenter=zone"] if exp == "tea_agrivln" else [f"experiment={exp}"]
        s = Runner(compose_run_cfg(root, tmp_path / exp, *over, name=exp)).run()
        scored[exp] = sorted(p.parent.name for p in (tmp_path / exp).glob("*/evaluate.json"))
        assert [(e["episode"], e["stage"]) for e in s["errors"]] == [("farm_2", "load")]
        assert s["skipped"] == [{"episode": "farm_2", "path": str(root / "farm_2" / "frames"),
                                 "reason": s["skipped"][0]["reason"]}]
        assert "missing 1 of 24 frames needed up to the label stop" in s["skipped"][0]["reason"]
    assert scored["tea_agrivln"] == scored["random"] == scored["oracle"] == ["farm_1", "village_1"]
    from tea.report.html import build_report

    page = build_report(tmp_path / "random", frames=False, figures=False).read_text()
    assert "skipped episodes (1)" in page and "missing 1 of 24 frames" in page  # the HTML report lists it too
    # the validator refuses it with the same message
    rep = V.validate_dataset(root, decode=False)
    assert [f"{p}" for p in rep.errors] == [f"{root / 'farm_2' / 'frames'}: {s['skipped'][0]['reason']}"]


def test_the_frame_check_runs_when_the_labels_are_broken(tmp_path):
    ep = _episode(tmp_path / "d", "farm_1", frames=blank_frames(10, h=36, w=64))
    (ep / "label.json").write_text("[")
    (ep / "frames" / "frame_1'0.jpg").unlink()
    reasons = [p.reason for p in V.validate_episode(ep, decode=False)]
    assert any(r.startswith("invalid JSON") for r in reasons)
    assert "missing 1 of 11 frames up to the last one, frame_2'0.jpg: frame_1'0.jpg" in reasons


def test_a_1280x720_episode_in_a_640x360_split(synth_split, tmp_path):
    """Validator and run agree (one warning for the episode), the run (TEA, GT metrics) finishes, and TEA works on
    640x360: the evidence image of the big episode is 640x360."""
    root = tmp_path / "split"
    shutil.copytree(synth_split, root)
    frames = root / "village_1" / "frames"
    for f in frames.glob("*.jpg"):
        big = cv2.resize(cv2.imread(str(f)), (1280, 720), interpolation=cv2.INTER_LINEAR)
        cv2.imwrite(str(f), big)
    want = (f"{frames}: warning: frames of 1280x720 (e.g. frame_0'0.jpg): resized to 640x360 when read "
            "(dataset.frame_size)")
    rep = V.validate_dataset(root)
    assert not rep.errors and [str(p) for p in rep.warnings] == [want]  # once, not once per frame
    assert [str(p) for p in load_dataset(root).warnings] == [want]
    out = tmp_path / "run"
    s = Runner(compose_run_cfg(root, out, "segmenter=zone", "evidence.save=tea", "evidence.max_per_episode=1",
                               name="mixed")).run()
    assert s["count"] == 2 and not s["errors"] and s["traversability"]["steps"] > 0
    assert (out / "village_1" / "tea_metrics.json").is_file()
    shots = sorted((out / "village_1" / "evidence").glob("*/image.jpg"))
    assert shots and cv2.imread(str(shots[0])).shape[:2] == (360, 640)
    # strict: the episode is refused at load, by the validator with the same words
    assert [e.reason for e in load_dataset(root, strict=True).errors] == ["frame size 1280x720, expected 640x360"]
    assert "frame size 1280x720, expected 640x360" in [p.reason for p in V.validate_dataset(root, strict=True).errors]


# --------------------------------------------------------------------------- messages at scale


def test_no_usable_episode_counts_reasons_and_points_to_the_validator(tmp_path):
    from tea.core.errors import PreflightError

    root = tmp_path / "broken"
    for i in range(1, 13):
        ep = _episode(root, f"farm_{i}", last_tick=2)  # frames end before the label stop
        if i > 9:
            (ep / "info.json").unlink()
    with pytest.raises(PreflightError) as e:
        Runner(compose_run_cfg(root, tmp_path / "run", "experiment=random", name="none")).run()
    msg = str(e.value)
    assert "none of its 12 episode(s) is usable" in msg and f"tea-validate {root}" in msg
    assert "9 x frames: missing N of N frames needed up to the label stop" in msg
    assert "3 x info.json: missing file" in msg and "\n" not in msg


def test_every_error_list_ends_with_more_and_names_the_file(tmp_path, caplog):
    from tea.score.protocol import format_summary

    root = tmp_path / "many"
    _episode(root, "village_1", frames=blank_frames(28, h=36, w=64))
    for i in range(1, 13):
        (_episode(root, f"farm_{i}", last_tick=2) / "info.json").unlink()
    with caplog.at_level(logging.WARNING, logger="tea"):
        s = Runner(compose_run_cfg(root, tmp_path / "run", "experiment=random", name="many")).run()
    assert s["count"] == 1 and len(s["skipped"]) == 12
    logged = [r.getMessage() for r in caplog.records if "skipped broken episode" in r.getMessage()]
    assert len(logged) == 11 and logged[-1].startswith("skipped broken episodes: +2 more")
    text = format_summary(s)
    assert text.count("info.json: missing file") == 8 and "  +4 more (errors.json)" in text
    assert f"  {root / 'farm_1' / 'info.json'}: missing file" in text
