"""Run folders trust nothing they find (issue 28): a resume and a summary re-derive every finished episode from its
predict.json and the labels; a tampered, stray or foreign episode is re-run, ignored or refused by name, never
counted and never a traceback. A run writes only into a run folder (``name``, ``out_dir`` / ``hydra.run.dir``), and a
read-only or full disk is one line naming the path."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tea.core.errors import ConfigError, FatalError, StorageError
from tea.eval import results
from tea.runtime.run_folder import check_name, check_target
from tea.runtime.runner import Runner
from tests.conftest import compose_run_cfg

ROOT = Path(__file__).resolve().parents[2]
EPISODES = ("farm_1", "village_1")


def cfg(split, out, *overrides):
    return compose_run_cfg(split, out, "experiment=oracle", *overrides, name="trust")


@pytest.fixture(scope="module")
def clean(synth_split, tmp_path_factory):
    """A finished oracle run (SR 1 on both episodes) and each episode's evaluate.json."""
    out = tmp_path_factory.mktemp("trust") / "run"
    s = Runner(cfg(synth_split, out)).run()
    assert s["count"] == 2 and s["SR"] == 1.0
    return out, {e: (out / e / "evaluate.json").read_text() for e in EPISODES}


@pytest.fixture
def run(clean, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(clean[0], out)
    return out


def _edit(key, value):
    def tamper(d: Path):
        ev = json.loads((d / "evaluate.json").read_text())
        ev[key] = value(ev[key]) if callable(value) else value
        (d / "evaluate.json").write_text(json.dumps(ev))
    return tamper


def _write(name, text):
    def tamper(d: Path):
        (d / name).write_text(text)
    return tamper


def _folder(name):
    def tamper(d: Path):
        (d / name).unlink()
        (d / name).mkdir()
    return tamper


def _truncate(d: Path):
    text = (d / "predict.json").read_text()
    (d / "predict.json").write_text(text[: len(text) // 2])


def _drop_last_prediction(d: Path):  # still valid JSON: the stop is gone, so the stored SR 1 no longer follows
    preds = json.loads((d / "predict.json").read_text())
    (d / "predict.json").write_text(json.dumps(preds[:-1]))


RUN_FILES = ("evaluate.json", "predict.json", "STL.json", "log.json", "episode.json")
TAMPER = {
    "SR 7": _edit("SR", 7),
    "NE -100": _edit("NE", -100.0),
    "NE NaN": _write("evaluate.json", '{"episode_id": "farm_1", "SR": 1, "NE": NaN, "ISR": [1, 1], "stop_t": 1.0, '
                                      '"type": "valid_stop", "path_length": 1.0, "label_stop_time": 1.0}'),
    "SR 1 -> 0 against its predict.json": _edit("SR", lambda v: 1 - v),
    "ISR 5 of 2": _edit("ISR", [5, 2]),
    "names another episode": _edit("episode_id", "village_1"),
    "predict.json truncated": _truncate,
    "predict.json without its stop": _drop_last_prediction,
    "evaluate.json 100k deep": _write("evaluate.json", "[" * 100_000),
    "episode.json calls -3": _write("episode.json", '{"calls": -3, "steps": 1}'),
    **{f"{f} invalid JSON": _write(f, "{broken") for f in RUN_FILES},
    **{f"{f} empty": _write(f, "") for f in RUN_FILES},
    **{f"{f} is a folder": _folder(f) for f in RUN_FILES},
}


@pytest.mark.parametrize("how", TAMPER)
def test_a_tampered_episode_is_run_again_never_counted(synth_split, clean, run, how):
    TAMPER[how](run / "farm_1")
    copy = run.parent / "tampered"
    shutil.copytree(run, copy)
    s = Runner(cfg(synth_split, run)).run()
    assert s["count"] == 2 and s["SR"] == 1.0 and s["NE"] >= 0 and s["missing"] == 0 and s["ignored"] == []
    for e in EPISODES:  # re-run: the episode is what the clean run wrote
        assert (run / e / "evaluate.json").read_text() == clean[1][e]
    with pytest.raises(results.UntrustedEpisode):  # the summary's and the resume's check, on its own
        results.trusted_episode(copy, "farm_1", _episodes(synth_split)["farm_1"], "a2a")


def test_the_episode_folder_replaced_by_a_file_is_run_again(synth_split, clean, run):
    shutil.rmtree(run / "farm_1")
    (run / "farm_1").write_text("not a folder")
    s = Runner(cfg(synth_split, run)).run()
    assert s["count"] == 2 and (run / "farm_1" / "evaluate.json").read_text() == clean[1]["farm_1"]


def _fifo(name):
    def tamper(d: Path):
        (d / name).unlink()
        os.mkfifo(d / name)
    return tamper


def _link(name, target):
    def tamper(d: Path):
        (d / name).unlink()
        (d / name).symlink_to(target)
    return tamper


def _huge(name):
    def tamper(d: Path):
        with open(d / name, "r+b") as f:  # sparse: costs no disk
            f.truncate(results.MAX_RUN_FILE_BYTES + 1)
    return tamper


SPECIAL = {  # files no reader may open blindly: a FIFO hangs the read, /dev/zero or a huge file fills the memory
    **{f"{f} is a FIFO": _fifo(f) for f in ("evaluate.json", "predict.json", "episode.json", "log.json")},
    "predict.json links to /dev/zero": _link("predict.json", "/dev/zero"),
    "evaluate.json links to /dev/zero": _link("evaluate.json", "/dev/zero"),
    "STL.json over the size limit": _huge("STL.json"),
}


@pytest.mark.parametrize("how", SPECIAL)
def test_a_special_or_huge_run_file_is_never_read_and_the_episode_runs_again(synth_split, clean, run, how):
    SPECIAL[how](run / "farm_1")
    with pytest.raises(results.UntrustedEpisode, match="regular file|more than"):
        results.trusted_episode(run, "farm_1", _episodes(synth_split)["farm_1"], "a2a")
    s = Runner(cfg(synth_split, run)).run()
    assert s["count"] == 2 and s["SR"] == 1.0 and s["ignored"] == []
    assert (run / "farm_1" / "evaluate.json").read_text() == clean[1]["farm_1"]


@pytest.mark.parametrize("how", ["SR 7", "predict.json truncated", "episode.json invalid JSON", "STL.json is a folder"])
def test_resume_strict_refuses_a_tampered_episode_by_name(synth_split, run, how):
    TAMPER[how](run / "farm_1")
    before = (run / "run.json").read_text()
    with pytest.raises(FatalError) as info:
        Runner(cfg(synth_split, run, "resume=strict")).run()
    msg = str(info.value)
    assert "resume=strict" in msg and "farm_1" in msg and "\n" not in msg
    assert (run / "run.json").read_text() == before  # refused before anything is written


def test_stray_folders_are_ignored_with_a_warning(synth_split, run, caplog):
    shutil.copytree(run / "farm_1", run / "farm_1_copy")  # a copy of another episode's files
    shutil.copytree(run / "farm_1", run / "farm_7")  # a dataset-like id holding farm_1's evaluate.json
    shutil.copytree(run / "farm_1", run / "farm_9")  # ... and one whose files were renamed to match it
    for name in ("evaluate.json", "predict.json"):
        p = run / "farm_9" / name
        p.write_text(p.read_text().replace('"farm_1"', '"farm_9"'))
    s = Runner(cfg(synth_split, run)).run()
    assert s["count"] == 2 and s["SR"] == 1.0
    assert sorted(i["episode"] for i in s["ignored"]) == ["farm_1_copy", "farm_7", "farm_9"]
    assert json.loads((run / "summary.json").read_text())["count"] == 2
    warned = " ".join(r.getMessage() for r in caplog.records if r.levelname == "WARNING")
    assert "farm_1_copy" in warned and "farm_7" in warned and "farm_9" in warned


def test_an_episode_of_another_config_is_refused_by_name(synth_split, run, tmp_path):
    other = tmp_path / "other"
    Runner(cfg(synth_split, other, "seed=5")).run()  # same scores, another config hash
    shutil.rmtree(run / "village_1")
    shutil.copytree(other / "village_1", run / "village_1")
    with pytest.raises(FatalError) as info:
        Runner(cfg(synth_split, run)).run()
    msg = str(info.value)
    assert "village_1" in msg and "another config" in msg and "\n" not in msg
    # a summary never counts it either
    h = json.loads((run / "run.json").read_text())["config_hash"]
    s, _ = results.run_summary(run, list(_episodes(synth_split).values()), results.get_protocol("a2a"),
                               config_hash=h)
    assert s["count"] == 1 and s["missing_ids"] == ["village_1"] and "another config" in s["ignored"][0]["reason"]


@pytest.mark.parametrize("text", ["{broken", "", "[" * 100_000, "[1, 2]"])
def test_an_unreadable_run_json_is_one_line(synth_split, run, text):
    (run / "run.json").write_text(text)
    with pytest.raises(FatalError) as info:
        Runner(cfg(synth_split, run)).run()
    assert "run.json" in str(info.value) and "\n" not in str(info.value)


def test_a_summary_never_counts_a_tampered_episode(synth_split, run):
    TAMPER["SR 1 -> 0 against its predict.json"](run / "village_1")
    eps = _episodes(synth_split)
    s, scored = results.run_summary(run, [eps["farm_1"]], results.get_protocol("a2a"),
                                    labels=lambda ids: {i: eps[i] for i in ids if i in eps})
    assert s["count"] == 1 and [r.episode_id for r in scored] == ["farm_1"]  # village_1 is outside the selection
    assert s["ignored"][0]["episode"] == "village_1" and "disagrees" in s["ignored"][0]["reason"]


def test_tea_metrics_json_is_checked_too(synth_split, tea_run_dir, tmp_path):
    run = tmp_path / "tea"
    shutil.copytree(tea_run_dir, run)
    ep = _episodes(synth_split)["farm_1"]
    results.trusted_episode(run, "farm_1", ep, "a2a")  # as written: trusted
    for text in ("{broken", '{"steps": -5}', '{"alarm": {"tp": "many"}}', '{"nope": 1}', "[" * 100_000):
        (run / "farm_1" / "tea_metrics.json").write_text(text)
        with pytest.raises(results.UntrustedEpisode, match="tea_metrics.json"):
            results.trusted_episode(run, "farm_1", ep, "a2a")


def _episodes(split):
    from tea.data.a2a import load_dataset

    return {ep.episode_id: ep for ep in load_dataset(split).episodes}


# --------------------------------------------------------------------------- a run writes only into a run folder


def test_a_repeats_name_is_one_folder_below_its_run():
    assert check_name("aa/repeat-0") == "aa/repeat-0"  # tea.runtime.repeat's runs: results/aa/repeat-0


@pytest.mark.parametrize("name", ["../conf", "a/b", "", ".", "..", "x\\y", "../conf/repeat-1", "a/b/repeat-2"])
def test_a_run_name_is_one_folder_name(synth_split, tmp_path, name):
    with pytest.raises(ValueError):
        check_name(name)
    with pytest.raises(ConfigError, match="name="):
        Runner(compose_run_cfg(synth_split, tmp_path / "out", "experiment=oracle", name=name or '""'))


def test_only_new_empty_or_run_folders_are_written(synth_split, tmp_path, run):
    home = tmp_path / "home"
    home.mkdir()
    (home / "notes.txt").write_text("mine")
    with pytest.raises(FatalError, match="not a run folder") as info:
        Runner(cfg(synth_split, home)).run()
    assert "\n" not in str(info.value) and sorted(p.name for p in home.iterdir()) == ["notes.txt"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(FatalError, match="not a folder"):
        check_target(tmp_path / "file")
    for ok in (tmp_path / "new", run):  # absent, or a run folder (resumed)
        check_target(ok)
    shards = tmp_path / "parent"
    (shards / "shard-0-of-2").mkdir(parents=True)
    (shards / ".run.lock").write_text("")
    check_target(shards)  # the parent of shard folders, a lock left by a run stopped before its run.json


@pytest.mark.parametrize("argv", [["name=../conf"], ["hydra.run.dir=HOME"]])
def test_run_py_refuses_a_target_that_is_no_run_folder(tmp_path, argv):
    (tmp_path / "conf").mkdir()
    (tmp_path / "conf" / "config.yaml").write_text("keep: me\n")  # what name=../conf overwrote
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "thesis.tex").write_text("keep")
    argv = [a.replace("HOME", str(tmp_path / "home")) for a in argv]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TEA_CACHE": str(tmp_path / "cache")}
    env.pop("HYDRA_FULL_ERROR", None)
    p = subprocess.run([sys.executable, str(ROOT / "run.py"), "experiment=oracle", *argv], capture_output=True,
                       text=True, cwd=tmp_path, env=env, timeout=300)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tea: "), p.stderr
    assert (tmp_path / "conf" / "config.yaml").read_text() == "keep: me\n"
    assert sorted(q.name for q in (tmp_path / "conf").iterdir()) == ["config.yaml"]
    assert sorted(q.name for q in (tmp_path / "home").iterdir()) == ["thesis.tex"]


# --------------------------------------------------------------------------- file-system faults are one line


def _fail_writes(monkeypatch, code, when):
    """Writes through the one atomic-write layer raise ``OSError(code)`` where ``when(path)`` (as a read-only
    mount or a full disk does; tests run as root, so chmod would not stop them)."""
    import tea.core.jsonio as jsonio

    real = jsonio.write_text_atomic

    def write(path, text):
        if when(Path(path)):
            raise OSError(code, os.strerror(code), str(path))
        return real(path, text)

    monkeypatch.setattr(jsonio, "write_text_atomic", write)


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC])
def test_a_summary_that_cannot_be_written_is_one_line(synth_split, run, monkeypatch, capsys, code):
    from tea.runtime import app

    old = (run / "summary.json").read_text()
    shutil.rmtree(run / "village_1")  # one episode to run, then the summary
    _fail_writes(monkeypatch, code, lambda p: p.name == "summary.json")
    with pytest.raises(SystemExit) as info:
        app.main(cfg(synth_split, run))
    assert info.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(run / "summary.json") in err[0] and os.strerror(code) in err[0]
    assert (run / "village_1" / "evaluate.json").is_file()  # the finished episode is kept
    assert (run / "summary.json").read_text() == old  # the previous summary stays whole
    assert not list(run.glob(".summary.json.*"))


def test_a_full_disk_while_writing_episodes_stops_the_run_keeping_finished_ones(synth_split, tmp_path, monkeypatch):
    out = tmp_path / "full"
    seen = []

    def second_episode(p: Path):
        if p.name == "predict.json":
            seen.append(p)
        return p.name == "predict.json" and len(seen) > 1

    _fail_writes(monkeypatch, errno.ENOSPC, second_episode)
    with pytest.raises(StorageError) as info:
        Runner(cfg(synth_split, out, "workers=1")).run()
    msg = str(info.value)
    assert "\n" not in msg and "No space left" in msg and "predict.json" in msg
    done = [e for e in EPISODES if (out / e / "evaluate.json").is_file()]
    assert len(done) == 1  # the first episode stays; the summary (written before the error) counts it
    s = json.loads((out / "summary.json").read_text())
    assert s["count"] == 1 and s["interrupted"] is True


def test_a_read_only_run_folder_is_refused_before_the_first_episode(synth_split, tmp_path, monkeypatch):
    _fail_writes(monkeypatch, errno.EROFS, lambda p: p.name == "run.json")
    with pytest.raises(StorageError, match="run.json: Read-only file system"):
        Runner(cfg(synth_split, tmp_path / "ro")).run()
    assert not (tmp_path / "ro" / "farm_1").exists()


def test_the_summary_is_replaced_whole_or_not_at_all(tmp_path, monkeypatch):
    """A disk that fills up half-way through the summary's temp file leaves the old summary.json as it was."""
    results.write_summary(tmp_path, {"count": 12})
    real = Path.write_text

    def half(self, text, *a, **k):
        if ".summary.json." in self.name:
            real(self, text[: len(text) // 2], *a, **k)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
        return real(self, text, *a, **k)

    monkeypatch.setattr(Path, "write_text", half)
    with pytest.raises(OSError):
        results.write_summary(tmp_path, {"count": 13})
    assert json.loads((tmp_path / "summary.json").read_text()) == {"count": 12}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_a_run_folder_hydra_cannot_make_is_one_line(tmp_path):
    """Hydra makes ``hydra.run.dir`` before the task runs: on a read-only disk, a full one or under a file its
    OSError is one line naming the path (here: under a file, the one fault a test can make as root)."""
    (tmp_path / "file").write_text("x")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TEA_CACHE": str(tmp_path / "cache")}
    env.pop("HYDRA_FULL_ERROR", None)
    p = subprocess.run([sys.executable, str(ROOT / "run.py"), "experiment=oracle",
                        f"hydra.run.dir={tmp_path / 'file' / 'run'}"], capture_output=True, text=True, cwd=tmp_path,
                       env=env, timeout=300)
    assert p.returncode == 1, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0] == f"tea: cannot write {tmp_path / 'file' / 'run'}: Not a directory", p.stderr


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC])
def test_any_other_write_fault_of_a_run_is_one_line(synth_split, tmp_path, monkeypatch, capsys, code):
    from tea.runtime import app

    def fails(cfg):  # e.g. repeats.json of repeat=K, written outside the run folder's own writes
        raise OSError(code, os.strerror(code), str(tmp_path / "repeats.json"))

    monkeypatch.setattr(app, "_run_checked", fails)
    with pytest.raises(SystemExit) as info:
        app.main(cfg(synth_split, tmp_path / "run"))
    assert info.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path / "repeats.json") in err[0] and os.strerror(code) in err[0]
