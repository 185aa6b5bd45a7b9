"""manifest.json: constraints hash, seeds, machine, the split's content digest, the models' identities."""

import hashlib
import json
from pathlib import Path

from tea.data.digest import split_digest
from tea.runtime.manifest import seeds

ROOT = Path(__file__).resolve().parents[2]


def test_a_run_writes_its_manifest(tea_run_dir, synth_split):
    m = json.loads((tea_run_dir / "manifest.json").read_text())
    assert m["constraints_sha256"] == hashlib.sha256((ROOT / "constraints.txt").read_bytes()).hexdigest()
    assert m["seeds"]["seed"] == 0 and "generation.seed" in m["seeds"]
    assert m["machine"]["cpu_count"] >= 1 and isinstance(m["machine"]["gpus"], list)
    assert m["data"]["root"] == str(Path(synth_split).resolve())
    assert sorted(m["data"]["episodes"]) == ["farm_1", "village_1"]
    assert m["data"]["digest"] == split_digest(synth_split, ["farm_1", "village_1"])["digest"]
    assert m["models"]["decider"]["name"].startswith("heuristic")
    run = json.loads((tea_run_dir / "run.json").read_text())
    assert run["git"] is None or set(run["git"]) == {"commit", "dirty"}
    assert len(run["prompt_hashes"]) > 3 and {"scipy", "statsmodels", "numpy"} <= set(run["libraries"])


def test_split_digest_is_cached_and_sees_a_change(tmp_path):
    root = tmp_path / "split"
    (root / "farm_1" / "frames").mkdir(parents=True)
    (root / "farm_1" / "label.json").write_text("{}")
    (root / "farm_1" / "frames" / "0.jpg").write_bytes(b"abc")
    (root / "ground_categories.json").write_text("{}")
    cache = tmp_path / "c.json"
    a = split_digest(root, ["farm_1"], cache)
    assert cache.is_file() and a["files"] == 3
    assert split_digest(root, ["farm_1"], cache) == a  # from the cache
    (root / "farm_1" / "frames" / "0.jpg").write_bytes(b"abcd")
    b = split_digest(root, ["farm_1"], cache)
    assert b["episodes"]["farm_1"] != a["episodes"]["farm_1"] and b["digest"] != a["digest"]


def test_seeds_are_found_at_any_depth():
    assert seeds({"seed": 1, "a": {"seed": 2, "b": {"noise_seed": 3}}, "x": 4}) == {
        "seed": 1, "a.seed": 2, "a.b.noise_seed": 3}
