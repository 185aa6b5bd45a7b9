"""The run records: one key per field on write, the legacy keys still read, summary.json's layout."""

import json

from tea.core.records import EpisodeRow, ErrorRecord, RunSummary, error_rows


def test_error_rows_keep_the_keys_and_order_each_writer_wrote():
    # what preflight / merge (load), the runner (data, run, infrastructure) and rescoring write
    load = ErrorRecord("farm_1", "/d/farm_1/info.json", "bad", kind="data", stage="load").to_json()
    assert list(load) == ["episode", "path", "reason", "kind", "stage"]
    run = ErrorRecord("farm_1", reason="boom", kind="run", calls=0).to_json()
    assert run == {"episode": "farm_1", "reason": "boom", "kind": "run", "calls": 0}  # 0 calls is still written
    assert list(ErrorRecord("f", "p", "r", source="run").to_json()) == ["episode", "path", "reason", "source"]


def test_legacy_episode_id_is_read_as_episode():
    old = {"episode_id": "farm_2", "path": "/r/farm_2/predict.json", "reason": "unreadable", "source": "run"}
    rec = ErrorRecord.from_json(old)
    assert rec.episode == "farm_2" and rec.source == "run"
    assert rec.to_json() == {"episode": "farm_2", "path": old["path"], "reason": "unreadable", "source": "run"}
    assert ErrorRecord.from_json({"episode": "a", "episode_id": "b"}).episode == "a"  # the current key wins
    assert error_rows([old, rec])[0] == rec and error_rows([old, rec])[1] is rec


def test_summary_lists_load_errors_as_skipped_and_round_trips():
    errors = [ErrorRecord("farm_1", "/d/farm_1", "bad", kind="data", stage="load"),
              ErrorRecord("farm_2", reason="boom", kind="run", calls=3)]
    s = RunSummary(protocol={"name": "a2a"}, context={"name": "x", "mode": "open_loop"}, model_calls=5,
                   plan_failed_ids=["farm_3"], interrupted=False, scores={"count": 1, "SR": 1.0},
                   missing_ids=["farm_4"], errors=errors, breakdown={"scene": {}}, ignored=[], scope="folder")
    d = s.to_json()
    assert list(d)[:6] == ["protocol", "name", "mode", "model_calls", "plan_failed", "plan_failed_ids"]
    assert d["plan_failed"] == 1 and d["missing"] == 1
    assert d["skipped"] == [{"episode": "farm_1", "path": "/d/farm_1", "reason": "bad"}]
    back = RunSummary.from_json(json.loads(json.dumps(d)), score_keys=("count", "SR"))
    assert back == s and back.to_json() == d


def test_a_rescored_summary_of_an_old_folder_names_its_errors_by_episode():
    d = {"protocol": {}, "count": 0, "errors": [{"episode_id": "farm_1", "path": "p", "reason": "r", "source": "run"}]}
    assert RunSummary.from_json(d).errors == [ErrorRecord("farm_1", "p", "r", source="run")]


def test_episode_row_writes_every_column():
    row = EpisodeRow(id="farm_1", SR=1)
    assert row.to_json()["NE"] is None and list(row.to_json())[0] == "id"
