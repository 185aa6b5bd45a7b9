"""Split presets (A2A's size and mix) and a resumable, interruptible, worker-count-independent generator."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from tea.core.types import GROUND_CATEGORIES, SCENES, frame_name
from tea.data.synth import generate as gen
from tea.data.synth.generate import GenerationInterrupted, SynthParams, generate_split, split_params
from tea.data.synth.presets import PRESETS, scaled_counts, scene_assignment

# a tiny scaled-down A2A split: 2 episodes in each of two scenes, one robot's masks
TINY = SynthParams(episodes_per_scene=2, seed=5, scenes=("village", "forest"), robots=("dog",), preset="a2a")


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def tiny_split(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny") / "split"
    generate_split(out, TINY, workers=2)
    return out


# --------------------------------------------------------------------------- the preset's counts


def test_a2a_preset_has_a2a_counts():
    p = PRESETS["a2a"]
    assert set(p.ground_counts) == set(SCENES) and sum(p.subtask_counts.values()) == p.episodes_per_scene
    assert all(sum(v) == p.episodes_per_scene and len(v) == len(GROUND_CATEGORIES) for v in p.ground_counts.values())
    grounds, subtasks = Counter(), Counter()
    for scene in SCENES:
        a = scene_assignment("a2a", 0, scene, p.episodes_per_scene)
        assert len(a) == 260
        assert Counter(g for _, g in a) == {g: c for g, c in zip(GROUND_CATEGORIES, p.ground_counts[scene]) if c}
        grounds.update(g for _, g in a)
        subtasks.update(s for s, _ in a)
    assert sum(grounds.values()) == 1560
    # the shares derived from the paper's tables (presets.py): 0.37 / 0.13 / 0.25 / 0.25, 51.5 % two-subtask
    assert [grounds[g] for g in GROUND_CATEGORIES] == [577, 203, 390, 390]
    assert subtasks[2] == 804 and sum(v for k, v in subtasks.items() if k >= 3) == 756


def test_scaled_preset_keeps_the_mix_and_depends_on_the_seed():
    assert scaled_counts((15, 51, 58, 136), 260, 10) == [1, 2, 2, 5]
    assert sum(scaled_counts((219, 19, 0, 22), 260, 7)) == 7
    a, b = (scene_assignment("a2a", s, "farm", 20) for s in (0, 1))
    for i in (0, 1):  # same quotas, another order
        assert Counter(x[i] for x in a) == Counter(x[i] for x in b)
    assert a != b
    assert scene_assignment("a2a", 0, "farm", 20) == a  # deterministic


def test_preset_size_wins_over_the_config_default_and_unknown_preset_is_refused():
    assert split_params(2, 0, preset="a2a").episodes_per_scene == 260
    assert split_params(2, 0, preset=None, workers=2, progress=False).to_dict() == SynthParams(2, 0).to_dict()
    assert "preset" not in SynthParams(2, 0).to_dict()  # a preset-less split keeps its name
    with pytest.raises(ValueError, match="unknown split preset 'a2b'"):
        generate_split(Path("/nonexistent/never"), SynthParams(1, 0, preset="a2b"))


def test_tiny_preset_split_is_valid_and_follows_its_quotas(tiny_split):
    from tea.data.validate import validate_dataset

    report = validate_dataset(tiny_split)
    assert report.ok(), report.summary()
    manifest = json.loads((tiny_split / gen.MANIFEST).read_text())
    assert manifest["preset"] == "a2a" and len(manifest["episodes"]) == 4
    for scene in TINY.scenes:
        want = scene_assignment("a2a", TINY.seed, scene, 2)
        for n in (1, 2):
            gt = json.loads((tiny_split / f"{scene}_{n}" / "gt" / "gt.json").read_text())
            assert (gt["subtask_count"], gt["ground"]) == want[n - 1]
            assert len(gt["subtasks"]) == gt["subtask_count"]
    assert not [p for p in tiny_split.iterdir() if p.name.startswith(".")]


def test_same_bytes_whatever_the_worker_count(tiny_split, tmp_path):
    one = tmp_path / "one"
    generate_split(one, TINY, workers=1)
    assert _digest(one) == _digest(tiny_split)


# --------------------------------------------------------------------------- resume


def test_resume_makes_only_the_missing_and_damaged_episodes(tiny_split, tmp_path, monkeypatch):
    out = tmp_path / "split"
    shutil.copytree(tiny_split, out)
    want = _digest(out)
    (out / gen.MANIFEST).unlink()  # an unfinished split has no manifest yet
    shutil.rmtree(out / "forest_2")  # never written
    (out / "village_2" / "frames" / frame_name(4)).unlink()  # damaged by hand
    (out / ".forest_1.tmp-999999999").mkdir()  # half-written by a killed worker (dead PID)
    made = []
    real = gen.generate_episode
    monkeypatch.setattr(gen, "generate_episode", lambda root, s, n, p: made.append(f"{s}_{n}") or real(root, s, n, p))
    generate_split(out, TINY, workers=1)
    assert sorted(made) == ["forest_2", "village_2"]
    assert _digest(out) == want


def test_a_split_folder_of_other_parameters_is_refused(tiny_split, tmp_path):
    out = tmp_path / "split"
    shutil.copytree(tiny_split, out)
    with pytest.raises(ValueError, match="other parameters.*seed"):
        generate_split(out, SynthParams(2, 6, TINY.scenes, TINY.robots, preset="a2a"))


def test_interrupted_split_continues_where_it_stopped(tmp_path, monkeypatch):
    from tea.data.synth import ensure_synthetic

    made = []
    real = gen.generate_episode

    def stop_at_the_second(root, s, n, p):
        if len(made) == 1:
            raise KeyboardInterrupt
        made.append(f"{s}_{n}")
        return real(root, s, n, p)

    monkeypatch.setattr(gen, "generate_episode", stop_at_the_second)
    kw = dict(scenes=["garden"], robots=["dog"], workers=1, progress=False)
    with pytest.raises(GenerationInterrupted, match="1 of 2 episodes") as e:
        ensure_synthetic(tmp_path, 2, 4, **kw)
    assert isinstance(e.value, KeyboardInterrupt)  # a caller's Ctrl-C handling still sees a Ctrl-C
    partial = [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]
    assert len(partial) == 1 and sorted(p.name for p in partial[0].iterdir() if not p.name.startswith(".")) == ["garden_1"]
    assert not [p for p in partial[0].iterdir() if ".tmp-" in p.name]  # the interrupted episode left nothing

    made.clear()
    made.append("sentinel")  # (the stub now lets every episode through: len(made) != 1)
    monkeypatch.setattr(gen, "generate_episode", lambda root, s, n, p: made.append(f"{s}_{n}") or real(root, s, n, p))
    final = ensure_synthetic(tmp_path, 2, 4, **kw)
    assert made == ["sentinel", "garden_2"]  # garden_1 was kept
    assert json.loads((final / gen.MANIFEST).read_text())["episodes"][0]["episode_id"] == "garden_1"
    assert sorted(p.name for p in tmp_path.iterdir()) == [final.name]  # no partial folder, no lock file


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "kill"])
def test_ctrl_c_with_workers_prints_one_line_and_keeps_finished_episodes(tmp_path, sig):
    """A terminal Ctrl-C (SIGINT to the whole process group) or a ``kill`` (SIGTERM to the generator alone) while
    two workers generate: one line on stderr, no traceback, exit 128 + the signal, no worker left, only complete
    episodes on disk; then the same command finishes the split."""
    out = tmp_path / "split"
    cmd = [sys.executable, "-m", "tea.data.synth", "--out", str(out), "--preset", "a2a", "--episodes-per-scene",
           "3", "--scenes", "farm", "--robots", "dog", "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 300
    while not (out / "farm_1").is_dir() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # wait for the first finished episode (an event, not a duration)
    assert proc.poll() is None, "generation ended before it could be interrupted"
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0] and "continues" in lines[0], err
    assert "Traceback" not in err
    gone = time.monotonic() + 60
    while time.monotonic() < gone:  # the whole group (the workers, the pool's server) goes with the parent
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail("a worker or the pool's server outlived the interrupted generator")
    kept = sorted(p.name for p in out.iterdir() if p.name.startswith("farm_"))
    assert "farm_1" in kept and not [p for p in out.iterdir() if ".tmp-" in p.name]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert len(json.loads((out / gen.MANIFEST).read_text())["episodes"]) == 3
