"""tea-merge: shards of one run joined into one run folder whose summary is exactly the unsharded run's."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tea.data.synth import ensure_synthetic
from tea.runtime.merge import MergeError, complete_shard_sets, main as merge_main, merge_runs
from tea.runtime.runner import Runner
from tests.runtime.test_run import make_cfg


@pytest.fixture(scope="module")
def split4(tmp_path_factory):
    """Four small A2A-format episodes of two scenes plus a broken one (reported by exactly one shard)."""
    from tests.conftest import make_episode

    root = tmp_path_factory.mktemp("split4")
    for eid, instr in (("farm_1", "Walk to the red pots."), ("farm_2", "Go forward, then stop at the bench."),
                       ("village_1", "Turn left at the tree and stop."), ("village_2", "Walk ahead to the gate.")):
        make_episode(root, eid, instruction=instr, extra_ticks=0)
    make_episode(root, "farm_9", extra_ticks=0)
    (root / "farm_9" / "label.json").write_text("[broken")
    return root


def _read(p: Path):
    return json.loads(p.read_text())


def test_merged_shards_reproduce_the_unsharded_summary(split4, tmp_path):
    full = tmp_path / "full"
    s_full = Runner(make_cfg(split4, full, "experiment=agrivln")).run()
    assert s_full["count"] == 4 and len(s_full["errors"]) == 1 and s_full["model_calls"] > 0

    sharded = tmp_path / "sharded"
    shard_sums = [Runner(make_cfg(split4, sharded, "experiment=agrivln", f"shard={i}/3")).run() for i in range(3)]
    dirs = [sharded / f"shard-{i}-of-3" for i in range(3)]
    assert [s["count"] for s in shard_sums] == [2, 2, 0]  # sorted ids, every 3rd; farm_9 (broken) is shard 2
    assert sum(len(s["errors"]) for s in shard_sums) == 1
    hashes = {_read(d / "run.json")["config_hash"] for d in dirs}
    assert hashes == {_read(full / "run.json")["config_hash"]}  # shard is result-neutral

    assert merge_main([str(sharded), *map(str, dirs), "--quiet"]) == 0
    merged = _read(sharded / "summary.json")
    assert merged == _read(full / "summary.json")  # exactly, breakdowns and errors included
    for ep in ("farm_1", "farm_2", "village_1", "village_2"):
        a, b = full / ep, sharded / ep
        assert _read(a / "evaluate.json") == _read(b / "evaluate.json")
        assert (a / "predict.json").read_bytes() == (b / "predict.json").read_bytes()
    # hard links by default: no second copy of the episode files
    src = next(d / "farm_1" for d in dirs if (d / "farm_1").exists())
    assert (src / "predict.json").stat().st_ino == (sharded / "farm_1" / "predict.json").stat().st_ino
    run = _read(sharded / "run.json")
    assert run["shard"] is None and len(run["merged_from"]) == 3
    # the merged folder is a run folder: tea-eval rescores it to the same numbers
    from tea.eval.cli import main as tea_eval

    assert tea_eval([str(split4), str(sharded), "--quiet"]) == 0
    # merging again (e.g. after rerunning a shard) is harmless
    assert merge_runs(sharded, dirs, quiet=True) == merged


def test_partial_merge_counts_missing_and_refusals(split4, tmp_path, capsys):
    base = tmp_path / "runs"
    for i in range(2):
        Runner(make_cfg(split4, base, "experiment=random", f"shard={i}/2")).run()
    d0, d1 = base / "shard-0-of-2", base / "shard-1-of-2"
    s = merge_runs(tmp_path / "part", [d0], quiet=True)
    assert s["missing"] == 4 - s["count"] and s["missing"] > 0

    other = tmp_path / "other"
    Runner(make_cfg(split4, other, "experiment=random", "agent.seed=7", "shard=1/2")).run()
    with pytest.raises(MergeError, match="different configs"):
        merge_runs(tmp_path / "bad", [d0, other / "shard-1-of-2"], quiet=True)
    assert merge_main([str(tmp_path / "bad2"), str(d0), str(other / "shard-1-of-2")]) == 2
    assert "config hashes differ" in capsys.readouterr().err
    with pytest.raises(MergeError, match="both shard 0/2"):
        merge_runs(tmp_path / "dup", [d0, d0], quiet=True)
    with pytest.raises(MergeError, match="run.json: missing"):
        merge_runs(tmp_path / "none", [tmp_path], quiet=True)
    assert merge_main([str(tmp_path / "ok"), str(d0), str(d1), "--copy", "--quiet"]) == 0
    assert (tmp_path / "ok" / "summary.json").exists()


def test_merge_into_a_folder_holding_more_keeps_its_whole_summary(split4, tmp_path, capsys):
    """The README-literal `tea-merge results/<name> results/<name>/shard-*` over a folder that already holds the
    full run: its summary.json still counts every episode it holds; merging into an input is refused."""
    base = tmp_path / "runs"
    full = Runner(make_cfg(split4, base, "experiment=random")).run()
    assert full["count"] == 4
    before = _read(base / "summary.json")
    for i in range(2):  # a quick subset, sharded
        Runner(make_cfg(split4, base, "experiment=random", "dataset.limit=2", f"shard={i}/2")).run()
    shards = sorted(base.glob("shard-*"))
    assert merge_main([str(base), *map(str, shards)]) == 0
    out = capsys.readouterr().out
    after = _read(base / "summary.json")
    assert after["count"] == 4 and after["selection"] == {"episodes": 2, "finished": 2}
    for key in ("SR", "NE", "ISR", "types", "breakdown", "model_calls"):
        assert after[key] == before[key], key
    assert "also holds 2 finished episode(s) outside the shards' selection" in out

    assert merge_main([str(shards[0]), *map(str, shards)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("tea-merge: ") and "is also one of the folders to merge" in err and "\n" not in err


# --------------------------------------------------------------------------- merges are honest (issue 28)


@pytest.fixture(scope="module")
def two_shards(split4, tmp_path_factory):
    base = tmp_path_factory.mktemp("honest")
    for i in range(2):
        Runner(make_cfg(split4, base, "experiment=oracle", f"shard={i}/2")).run()
    return base / "shard-0-of-2", base / "shard-1-of-2"


def _copy_shards(two_shards, tmp_path):
    import shutil

    out = []
    for d in two_shards:
        shutil.copytree(d, tmp_path / d.name)
        out.append(tmp_path / d.name)
    return out


def test_a_shard_records_its_selection(two_shards):
    sel = _read(two_shards[1] / "run.json")["selection"]
    assert {k: sel[k] for k in ("scenes", "ids", "limit")} == {"scenes": None, "ids": None, "limit": None}
    assert sel["episodes"] == 2 and len(sel["ids_digest"]) == 16  # village_1 and farm_9 (broken) of 5 ids


@pytest.mark.parametrize("override, key", [("dataset.limit=4", "dataset.limit"),
                                           ("dataset.scenes=[farm]", "dataset.scenes"),
                                           ("dataset.ids=[farm_1,village_2]", "dataset.ids")])
def test_shards_of_different_selections_are_refused(split4, two_shards, tmp_path, capsys, override, key):
    other = tmp_path / "other"
    Runner(make_cfg(split4, other, "experiment=oracle", "shard=1/2", override)).run()
    assert merge_main([str(tmp_path / "m"), str(two_shards[0]), str(other / "shard-1-of-2"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "different selections" in err and key in err
    assert not (tmp_path / "m").exists()  # refused before anything is written


def test_a_shard_that_ran_other_episodes_is_refused(two_shards, tmp_path):
    d0, d1 = _copy_shards(two_shards, tmp_path)
    run = _read(d1 / "run.json")
    run["selection"]["ids_digest"] = "0" * 16  # e.g. run over another copy of the dataset
    (d1 / "run.json").write_text(json.dumps(run))
    with pytest.raises(MergeError, match="not shard 1/2 of the selection"):
        merge_runs(tmp_path / "m", [d0, d1], quiet=True)


def test_merge_inputs_are_re_derived(split4, two_shards, tmp_path, capsys):
    import shutil

    d0, d1 = _copy_shards(two_shards, tmp_path)
    tampered = next(e for e in ("farm_1", "farm_2", "village_1", "village_2") if (d0 / e).is_dir())
    ev = _read(d0 / tampered / "evaluate.json")
    (d0 / tampered / "evaluate.json").write_text(json.dumps({**ev, "SR": 7}))
    stray = d1 / "village_9"  # a copy of another episode, under an id of no dataset episode
    shutil.copytree(d1 / next(p.name for p in d1.iterdir() if (p / "evaluate.json").is_file()), stray)
    s = merge_runs(tmp_path / "m", [d0, d1], quiet=True)
    err = capsys.readouterr().err
    assert s["count"] == 3 and s["missing_ids"] == [tampered] and s["SR"] == 1.0
    assert tampered in err and "village_9" in err and not (tmp_path / "m" / "village_9").exists()
    # an episode of another config in a shard: refused by name
    other = tmp_path / "other"
    Runner(make_cfg(split4, other, "experiment=oracle", "seed=5", "shard=0/2")).run()
    shutil.rmtree(d0 / tampered)
    shutil.copytree(other / "shard-0-of-2" / tampered, d0 / tampered)
    with pytest.raises(MergeError, match=f"{tampered} in .*another config"):
        merge_runs(tmp_path / "m2", [d0, d1], quiet=True)


def test_a_merge_that_cannot_write_is_one_line(two_shards, tmp_path, capsys):
    (tmp_path / "file").write_text("x")  # OUT under a file: the write fault a test can make as root
    assert merge_main([str(tmp_path / "file" / "m"), *map(str, two_shards), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("tea-merge: cannot write ") and str(tmp_path / "file") in err and "\n" not in err


def test_shards_n_multirun_writes_every_shard_and_the_merged_folder(tmp_path):
    """``python run.py -m shards=N``: N jobs (here Hydra's basic launcher; tests/cluster runs SLURM and Ray), each
    shard's job.json and console line in its own folder, and at the end the merged run in the jobs' folder, equal
    to the unsharded run's. A shard set with a shard missing is not merged."""
    root = Path(__file__).resolve().parents[2]
    split = ensure_synthetic(tmp_path / "split", episodes_per_scene=1, seed=2, scenes=["farm", "village", "forest"],
                             progress=False)
    common = ["dataset=a2a", f"dataset.root={split}", "segmenter=zone", "progress=false", f"cache.dir={tmp_path / 'c'}"]

    def run(*args):
        p = subprocess.run([sys.executable, str(root / "run.py"), *args, *common], cwd=tmp_path, capture_output=True,
                           text=True, timeout=300)
        assert p.returncode == 0, p.stderr[-3000:]
        return p

    run(f"hydra.run.dir={tmp_path / 'full'}")
    p = run("-m", f"hydra.sweep.dir={tmp_path / 'sweep'}", "shards=2")
    ((job, shards),) = complete_shard_sets(tmp_path / "sweep")
    assert [d.name for d in shards] == ["shard-0-of-2", "shard-1-of-2"]
    for i, d in enumerate(shards):
        s, j = _read(d / "summary.json"), _read(d / "job.json")
        assert j["num"] == i and j["objective"] == s["SR"] and s["count"] > 0
        assert f"SR {s['SR']:.3f}  NE {s['NE']:.3f}  ISR {s['ISR']:.3f}" in p.stdout and f"-> {d}" in p.stdout
    assert "merged 2 shards" in p.stdout
    assert _read(job / "summary.json") == _read(tmp_path / "full" / "summary.json")
    assert "0 failed" in (tmp_path / "sweep" / "sweep.md").read_text()

    shutil.rmtree(shards[1])
    assert complete_shard_sets(tmp_path / "sweep") == []  # shard 1 of 2 missing: left for tea-merge


def test_shards_without_multirun_is_one_line_and_exit_2(tmp_path):
    root = Path(__file__).resolve().parents[2]
    p = subprocess.run([sys.executable, str(root / "run.py"), "shards=4"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and p.stderr.strip().count("\n") == 0 and "run it as a multirun" in p.stderr
    assert not (tmp_path / "results").exists()
