"""Run-folder files in the published format, and the rescoring CLI end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tea.eval import results as R
from tea.data.writer import write_episode
from tea.eval.cli import main
from tea.core.types import EVALUATE_KEYS
from tea.core.types import LabelSpan, Subtask
from tests.conftest import blank_frames

FWD, LEFT, RIGHT, STOP, WAIT = "[FORWARD]", "[LEFT ROTATE]", "[RIGHT ROTATE]", "[STOP]", "[WAIT]"
WORKED = (LabelSpan(0.0, 1.0, WAIT), LabelSpan(1.0, 8.0, FWD), LabelSpan(8.0, 10.0, LEFT),
          LabelSpan(10.0, 14.0, FWD), LabelSpan(14.0, 999.0, STOP))


def dump(path: Path, obj) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj), encoding="utf-8")
    return path


# --------------------------------------------------------------------------- predict.json


class TestPredict:
    def test_round_trip_with_extra(self, tmp_path):
        preds = {0: None, 1: FWD, 62: STOP, 3: "[LEFT ROTATE]"}
        path = R.write_predict(tmp_path / "farm_1", preds, extra={62: {"thought": "here", "action": "x"}})
        data = json.loads(path.read_text())
        assert [d["time"] for d in data] == ["0'0", "0'2", "0'6", "12'4"]
        assert data[-1] == {"time": "12'4", "action": STOP, "thought": "here"}  # extra cannot override
        assert R.read_predict(path) == preds

    def test_published_entries_with_judge(self, tmp_path):
        p = dump(tmp_path / "p.json", [{"time": "2'0", "action": "[FORWARD]", "judge": "True"},
                                       {"time": "2'2", "action": None, "judge": "False"}])
        assert R.read_predict(p) == {10: FWD, 11: None}

    @pytest.mark.parametrize(
        "content, message",
        [
            ({"time": "0'0"}, "expected a JSON list"),
            ([["0'0", FWD]], "entry 0: expected an object"),
            ([{"time": "0'3", "action": FWD}], "not on the 0.2 s grid"),
            ([{"time": "1.2", "action": FWD}], "not an A2A time string"),
            ([{"time": 1.2, "action": FWD}], "must be an S'D string"),
            ([{"time": "0'2"}], "needs keys 'time' and 'action'"),
            ([{"time": "0'2", "action": 3}], "string or null"),
            ([{"time": "0'2", "action": FWD}, {"time": "0'2", "action": STOP}], "entry 1: time \"0'2\" appears twice|appears twice"),
        ],
    )
    def test_bad_content_names_the_file(self, tmp_path, content, message):
        p = dump(tmp_path / "ep" / "predict.json", content)
        with pytest.raises(R.RunFileError, match=message) as err:
            R.read_predict(p)
        assert str(p) in str(err.value) and err.value.path == p

    def test_bad_json_and_missing(self, tmp_path):
        p = tmp_path / "predict.json"
        p.write_text("[{", encoding="utf-8")
        with pytest.raises(R.RunFileError, match="invalid JSON at line 1"):
            R.read_predict(p)
        with pytest.raises(R.RunFileError, match="missing file"):
            R.read_predict(tmp_path / "nope.json")


# --------------------------------------------------------------------------- STL, log, evaluate


class TestOtherFiles:
    def test_stl_round_trip(self, tmp_path):
        subtasks = [Subtask(1, "walk to the tree", "always", "tree reached"),
                    {"step": 2, "subtask": "stop", "start_condition": "tree reached", "end_condition": "Stop when ..."}]
        path = R.write_stl(tmp_path, subtasks)
        items = R.read_stl(path)
        assert len(items) == 2 and items[0]["subtask"] == "walk to the tree" and items[1]["step"] == 2
        dump(path, [{"step": 1, "subtask": "x"}])
        with pytest.raises(R.RunFileError, match="'start_condition'"):
            R.read_stl(path)

    def test_log_round_trip(self, tmp_path):
        log = [(0, ["doing", "pending"]), (5, ["done", "doing"]), (5, ["done", "done"])]
        path = R.write_log(tmp_path, log)
        data = json.loads(path.read_text())
        assert data[1] == {"time": "1'0", "subtask_list": [{"step": 1, "state": "done"}, {"step": 2, "state": "doing"}]}
        assert R.read_log(path) == log

    def test_log_published_shape(self, tmp_path):
        p = dump(tmp_path / "log.json", [{"time": "1'0", "subtask_list": [
            {"step": 2, "subtask": "b", "state": "pending"}, {"step": 1, "subtask": "a", "state": "done"}]}])
        assert R.read_log(p) == [(5, ["done", "pending"])]  # ordered by step
        dump(p, [{"time": "1'0", "subtask_list": [{"step": 1}]}])
        with pytest.raises(R.RunFileError, match="string 'state'"):
            R.read_log(p)

    def test_evaluate_round_trip(self, tmp_path):
        rec = {"episode_id": "farm_1", "SR": 1, "NE": 0.5, "ISR": [2, 2], "stop_t": 12.0, "type": "valid_stop",
               "path_length": 15.0, "label_stop_time": 14.0}
        path = R.write_evaluate(tmp_path, dict(rec, extra="dropped"))
        assert R.read_evaluate(path) == rec
        dump(path, {"episode_id": "farm_1"})
        with pytest.raises(R.RunFileError, match="missing key"):
            R.read_evaluate(path)


# --------------------------------------------------------------------------- the CLI


def replay(labels, last_tick):
    out = {}
    for k in range(last_tick + 1):
        for i, s in enumerate(labels):
            if s.start_ms <= 200 * k < s.end_ms:
                out[k] = labels[i + 1].action if s.action == WAIT else s.action
                break
    return out


@pytest.fixture
def tiny(tmp_path):
    """Three dataset episodes and a run folder in the published format."""
    root, run = tmp_path / "a2a", tmp_path / "run"
    short = (LabelSpan(0.0, 0.7, WAIT), LabelSpan(0.7, 3.3, FWD), LabelSpan(3.3, 999.0, STOP))
    write_episode(root, "farm_1", "walk along the row", 15.0, WORKED, frames=blank_frames(2, h=36, w=64))
    write_episode(root, "forest_1", "go to the tree", 0.0, short, frames=blank_frames(2, h=36, w=64))
    write_episode(root, "village_2", "go home", 8.0, short, frames=blank_frames(2, h=36, w=64))
    (root / "ground_categories.json").write_text(json.dumps({"farm_1": "dirt", "forest_1": "Sparse plant"}))

    # farm_1: the worked example's valid stop at 12.0 (NE 2.727, SR 0), 3 subtasks, 1 done by then
    preds = replay(WORKED, 59)
    preds[60] = STOP
    R.write_predict(run / "farm_1", preds, extra={60: {"thought": "at the gate"}})
    R.write_stl(run / "farm_1", [Subtask(i, f"s{i}", "always" if i == 1 else "-", "-") for i in (1, 2, 3)])
    R.write_log(run / "farm_1", [(k, ["done", "doing", "pending"] if k >= 30 else ["doing", "pending", "pending"])
                                 for k in range(61)])
    # forest_1: wrong from the start -> deviation at 2.0, stop_t 0.0, length unknown: NE = 2.6 s * 1.3;
    # no STL.json: ISR total from the log
    dump(run / "forest_1" / "predict.json", [{"time": f"0'{2 * k}" if k < 5 else f"{k // 5}'{2 * (k % 5)}",
                                              "action": RIGHT, "judge": "False"} for k in range(11)])
    R.write_log(run / "forest_1", [(0, ["doing", "pending"])])
    # village_2: a folder without predict.json -> missing
    (run / "village_2").mkdir()
    R.write_log(run / "village_2", [(0, ["doing"])])
    # not in the dataset -> reported and skipped; a report folder -> ignored
    R.write_predict(run / "garden_9", {0: FWD})
    (run / "report").mkdir()
    (run / "report" / "index.html").write_text("<html/>")
    return root, run


def test_cli_rescoring(tiny, capsys):
    root, run = tiny
    assert main([str(root), str(run)]) == 0
    out = capsys.readouterr().out

    farm = json.loads((run / "farm_1" / "evaluate.json").read_text())
    assert list(farm) == list(EVALUATE_KEYS)
    assert farm == {"episode_id": "farm_1", "SR": 0, "NE": 2.727, "ISR": [1, 3], "stop_t": 12.0,
                    "type": "valid_stop", "path_length": 15.0, "label_stop_time": 14.0}
    forest = json.loads((run / "forest_1" / "evaluate.json").read_text())
    assert forest == {"episode_id": "forest_1", "SR": 0, "NE": 3.38, "ISR": [0, 2], "stop_t": 0.0,
                      "type": "deviation", "path_length": 0.0, "label_stop_time": 3.3}
    assert not (run / "village_2" / "evaluate.json").exists()
    assert not (run / "garden_9" / "evaluate.json").exists()

    summary = json.loads((run / "summary.json").read_text())
    assert summary["protocol"]["name"] == "a2a"
    assert summary["count"] == 2 and summary["missing"] == 1 and summary["missing_ids"] == ["village_2"]
    assert summary["unknown_ids"] == ["garden_9"] and summary["errors"] == []
    assert summary["SR"] == 0 and summary["NE"] == pytest.approx((2.727 + 3.38) / 2)
    assert summary["ISR"] == pytest.approx(1 / 5)
    assert summary["types"] == {"valid_stop": 1, "deviation": 1, "no_stop": 0}
    # the uncertainty beside the means: Wilson 95 % of 0 / 2, NE's standard error, the stopped-only figures
    assert summary["SR_ci"][0] == 0 and summary["SR_ci"][1] == pytest.approx(0.6576, abs=1e-4)
    assert summary["NE_se"] == pytest.approx(abs(2.727 - 3.38) / 2) and summary["no_stop_rate"] == 0
    assert summary["NE_stopped"] == pytest.approx(summary["NE"]) and summary["stopped"] == 2
    b = summary["breakdown"]
    assert b["subtasks"]["high"]["count"] == 1 and b["subtasks"]["other"]["count"] == 1  # forest: no STL
    assert b["ground"]["dirt"]["count"] == 1 and b["ground"]["sparse_plant"]["count"] == 1
    assert b["scene"]["farm"]["count"] == 1 and b["scene"]["village"]["count"] == 0
    assert b["scene"]["farm"]["SR_ci"][1] == pytest.approx(0.7935, abs=1e-4) and b["scene"]["village"]["SR_ci"] is None

    assert "2 episodes scored" in out and "missing predict.json: 1: village_2" in out
    assert "not in the dataset, skipped: 1: garden_9" in out
    assert "low (2 subtasks)" in out and "| Farm" in out and "Sparse Plant" in out


def test_cli_protocol_and_errors(tiny, capsys):
    root, run = tiny
    assert main([str(root), str(run), "--quiet"]) == 0
    whole = (run / "summary.json").read_bytes()
    assert main([str(root), str(run), "--protocol", "a2a_v0", "--quiet", "--ids", "farm_1"]) == 0
    farm = json.loads((run / "farm_1" / "evaluate.json").read_text())
    assert farm["SR"] == 1 and farm["ISR"] == [3, 3]  # v0: 2.727 m < 3 m
    # a selection's figures go beside the folder's summary, which is left as it is (and the CLI says so)
    assert (run / "summary.json").read_bytes() == whole
    assert "summary.json (the whole folder's) is not rewritten" in capsys.readouterr().err
    summary = json.loads((run / "summary-ids-farm_1.json").read_text())
    assert summary["protocol"]["name"] == "a2a_v0" and summary["count"] == 1 and summary["scope"] == "selection"
    assert summary["unknown_ids"] == ["forest_1", "garden_9", "village_2"]  # outside the selection

    with pytest.raises(SystemExit) as e:
        main([str(root), str(run), "--protocol", "nope"])
    assert e.value.code == 2
    assert "a2a, a2a_v0, a2a_v1" in capsys.readouterr().err

    assert main([str(root), str(run / "absent")]) == 1

    # a broken predict.json is reported, not scored and not counted as missing
    (run / "farm_1" / "predict.json").write_text('[{"time": "0\'3", "action": null}]')
    results, summary = R.rescore_run(root, run)
    assert [r.episode_id for r in results] == ["forest_1"]
    assert summary["missing"] == 1
    assert len(summary["errors"]) == 1 and summary["errors"][0]["episode"] == "farm_1"
    assert "0.2 s grid" in summary["errors"][0]["reason"]


# --------------------------------------------------------------------------- the folder's summary rule


@pytest.fixture
def twelve(tmp_path):
    """A 12-episode dataset and a run folder that finished all 12 (as `python run.py` leaves it)."""
    from tea.data.a2a import load_dataset

    root, run = tmp_path / "a2a", tmp_path / "run"
    short = (LabelSpan(0.0, 0.7, WAIT), LabelSpan(0.7, 3.3, FWD), LabelSpan(3.3, 999.0, STOP))
    ids = [f"{scene}_{n}" for scene in ("farm", "forest", "village") for n in (1, 2, 3, 10)]
    for i, eid in enumerate(ids):
        write_episode(root, eid, "walk on", 4.0 + i, short, frames=blank_frames(1, h=36, w=64))
    episodes = load_dataset(root, check_frames=False).episodes  # scoring needs no frames
    for i, ep in enumerate(episodes):  # a stop at a tick that varies with i: SR and NE differ per episode
        R.write_predict(run / ep.episode_id, {**{k: FWD for k in range(2 * i + 3)}, 2 * i + 3: STOP})
        R.score_episode_dir(ep, run / ep.episode_id)
        dump(run / ep.episode_id / "episode.json", {"calls": 2, "steps": 3, "scene": ep.scene, "ground": ep.ground,
                                                     "n_subtasks": None, "error": None})
    (run / "report").mkdir()  # not an episode
    return root, run, episodes


def test_a_subset_resume_never_shrinks_the_folder_summary(twelve):
    from tea.data.a2a import load_dataset
    from tea.score.protocol import A2A

    root, run, episodes = twelve
    full, scored = R.run_summary(run, episodes, A2A, context={"name": "x"})
    assert full["count"] == 12 and len(scored) == 12 and full["missing"] == 0 and full["scope"] == "folder"
    R.write_summary(run, full)
    # the second invocation: `dataset.limit=2` resumes the folder (both episodes finished before)
    two = load_dataset(root, limit=2, check_frames=False).episodes
    assert R.is_subset(run, two) and not R.is_subset(run, episodes)
    again, _ = R.run_summary(run, two, A2A, context={"name": "x"})
    assert again["count"] == 12 and again["model_calls"] == 24 and again["selection"] == {"episodes": 2, "finished": 2}
    for key in ("SR", "NE", "ISR", "types", "breakdown"):
        assert again[key] == full[key], key
    # the subset's own figures, in a file of their own
    label = R.selection_label(limit=2)
    sub, sub_scored = R.selection_summary(run, two, A2A, context={"name": "x"}, label=label)
    assert label == "limit-2" and sub["count"] == 2 and [r.episode_id for r in sub_scored] == ["farm_1", "farm_2"]
    assert sub["SR"] != full["SR"] or sub["NE"] != full["NE"]  # the test can tell the two apart
    assert sub["folder_episodes"] == 12 and sub["scope"] == "selection"
    path = R.write_selection_summary(run, label, sub)
    assert path.name == "summary-limit-2.json" and json.loads(path.read_text())["count"] == 2
    # a selection with an unfinished episode: missing counts this invocation's selection
    import shutil

    shutil.rmtree(run / "farm_2")
    part, _ = R.run_summary(run, two, A2A)
    assert part["count"] == 11 and part["missing_ids"] == ["farm_2"]


def test_write_run_summaries_adds_the_selection_file_only_for_a_subset(twelve):
    from tea.data.a2a import load_dataset
    from tea.score.protocol import A2A

    root, run, episodes = twelve
    full, scored, sub = R.write_run_summaries(run, episodes, A2A, label="all")
    assert full["count"] == 12 and sub is None and not list(run.glob("summary-*.json"))
    two = load_dataset(root, limit=2, check_frames=False).episodes
    again, _, (s2, s2_scored, path) = R.write_run_summaries(run, two, A2A, label=R.selection_label(limit=2))
    assert json.loads((run / "summary.json").read_text())["count"] == again["count"] == 12
    assert path == run / "summary-limit-2.json" and s2["count"] == len(s2_scored) == 2
    assert json.loads(path.read_text())["selection_label"] == "limit-2"


def test_folder_episodes_outside_the_selection_keep_their_breakdowns(twelve):
    from tea.score.protocol import A2A

    _, run, episodes = twelve
    full, _ = R.run_summary(run, episodes, A2A)
    none, scored = R.run_summary(run, [], A2A)  # scene / ground from each episode.json alone
    assert none["breakdown"] == full["breakdown"] and none["count"] == 12
    assert [r.episode_id for r in scored][:5] == ["farm_1", "farm_2", "farm_3", "farm_10", "forest_1"]


def test_selection_labels():
    assert R.selection_label() == "selection"
    assert R.selection_label(scenes=["farm", "forest"], limit=3) == "scenes-farm+forest_limit-3"
    assert R.selection_label(ids="farm_1") == "ids-farm_1"
    many = R.selection_label(ids=[f"farm_{i}" for i in range(9)])
    assert many.startswith("ids-9-") and many == R.selection_label(ids=[f"farm_{i}" for i in reversed(range(9))])
    assert "/" not in R.selection_label(scenes=["a/b"])


def test_module_entry_point(tiny):
    import subprocess
    import sys

    root, run = tiny
    proc = subprocess.run([sys.executable, "-m", "tea.eval.cli", str(root), str(run), "--by", "subtasks"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "SR 0.00" in proc.stdout and "Scene" not in proc.stdout


def test_per_tick_files_are_one_record_per_line_and_plain_json(tmp_path):
    import json

    from tea.core.jsonio import records_json
    from tea.eval.results import read_log, read_predict, write_log, write_predict

    write_predict(tmp_path, {0: "[FORWARD]", 1: None}, {0: {"thought": "é \"q\"\nnext"}})
    write_log(tmp_path, [(0, ["doing", "pending"]), (1, ["done", "doing"])])
    text = (tmp_path / "predict.json").read_text()
    assert text.count("\n") == 4 and json.loads(text)[0]["thought"] == 'é "q"\nnext'
    assert read_predict(tmp_path / "predict.json") == {0: "[FORWARD]", 1: None}
    assert read_log(tmp_path / "log.json") == [(0, ["doing", "pending"]), (1, ["done", "doing"])]
    assert records_json([]) == "[]\n" and json.loads(records_json([{"a": [1, {"b": None}]}])) == [{"a": [1, {"b": None}]}]
