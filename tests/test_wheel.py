"""The wheel ships the configs (conf/ as the package tea.conf) and every user tool as an entry point: build it,
install it into a fresh venv and run `tea-run --cfg job`, `tea-run --help`, the `tea-report` commands (tables,
figures, html, case study) and a short `tea-finetune` from a folder outside the repository."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def outer_site_dirs() -> list[str]:
    """The running interpreter's package folders (a README venv's site-packages, or the system's): the test venv
    sees the dependencies installed here, whichever interpreter runs the tests."""
    return [p for p in sys.path if p and Path(p).name in ("site-packages", "dist-packages") and Path(p).is_dir()]


@pytest.mark.slow
def test_wheel_install_runs_the_tools_outside_the_repo(tmp_path, tea_run_dir):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(ROOT / "tea", src / "tea", ignore=ignore)
    shutil.copytree(ROOT / "conf", src / "conf", ignore=ignore)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PIP_REQUIRE_VIRTUALENV", "VIRTUAL_ENV")}
    env["PIP_NO_INDEX"] = "1"  # nothing is downloaded: build with the installed setuptools, install without deps
    env["TEA_CHECKPOINTS"] = str(tmp_path / "checkpoints")

    def sh(*cmd, cwd=tmp_path, timeout=300):
        p = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
        assert p.returncode == 0, f"{cmd}\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}"
        return p

    sh(sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", tmp_path / "dist", "./src")
    wheel = next((tmp_path / "dist").glob("tea_agrivln-*.whl"))
    import zipfile

    names = zipfile.ZipFile(wheel).namelist()
    for name in ("tea/conf/config.yaml", "tea/conf/hydra/help/tea.yaml", "tea/conf/sweep/alarm_thresholds.yaml",
                 "tea/method/prompts/classify_system.txt", "tea/conf/finetune.yaml", "tea/conf/finetune/preset/smoke.yaml",
                 "tea/conf/hydra/job_logging/finetune.yaml", "tea/finetune/__main__.py",
                 "tea/report/templates/report.html", "tea/report/templates/layout.js", "tea/report/templates/label.html",
                 "tea/report/paper_numbers.json", "tea/data/synth/vocab.json",
                 "tea/data/synth/look.json"):
        assert name in names, name
    entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    scripts = zipfile.ZipFile(wheel).read(entry_points).decode()
    for tool in ("tea-run", "tea-eval", "tea-merge", "tea-report", "tea-finetune", "tea-validate", "tea-import"):
        assert f"{tool} = " in scripts, tool

    # a venv of its own for the wheel (--without-pip and the outer pip's --python: the venv needs no pip of its
    # own, which saves most of its cost); the dependencies come from the running interpreter's environment
    venv = tmp_path / "venv"
    sh(sys.executable, "-m", "venv", "--without-pip", venv)
    py, venv_bin = venv / "bin" / "python", venv / "bin"
    sh(sys.executable, "-m", "pip", "--python", py, "install", "-q", "--no-deps", wheel)
    # after the install, so pip never sees (nor touches) the outer environment's own tea-agrivln; plain path lines
    # are not processed as site dirs, so the outer editable install's .pth / finder stays out of this venv
    purelib = sh(py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").stdout.strip()
    (Path(purelib) / "zz_outer_env.pth").write_text("\n".join(outer_site_dirs()) + "\n")

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = sh(py, "-c", "import tea; print(tea.__file__)", cwd=elsewhere).stdout
    assert str(venv) in where  # the wheel's copy, not the checkout

    # the tools from the wheel, each from a folder outside the repository. They are independent of one another
    # (each writes its own output; html writes into the run folder, so it gets a copy of its own), so they run as
    # processes side by side and are checked one by one once all have finished: the same commands and the same
    # checks as run one after the other, in the wall time of the slowest (each process imports the package anew)
    run, run_html = tmp_path / "run", tmp_path / "run-html"
    shutil.copytree(tea_run_dir, run)
    shutil.copytree(tea_run_dir, run_html)
    import importlib.util

    with_hf = importlib.util.find_spec("transformers") is not None  # the venv sees this interpreter's packages
    split = tmp_path / "split"
    if with_hf:
        from tests.finetune.conftest import write_fake_episode

        write_fake_episode(split, "forest_1", "sparse_plant")
        write_fake_episode(split, "mountain_1", "sparse_plant", shift=20)
    logs = tmp_path / "logs"
    logs.mkdir()
    jobs = {}

    def start(key, *cmd, cwd=elsewhere):
        out, err = (logs / f"{key}.out").open("w"), (logs / f"{key}.err").open("w")
        with out, err:
            jobs[key] = (cmd, subprocess.Popen([str(c) for c in cmd], cwd=cwd, env=env, stdout=out, stderr=err, text=True))

    def done(key, timeout=300):
        cmd, p = jobs[key]
        try:
            p.wait(timeout=timeout)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        out, err = (logs / f"{key}.out").read_text(), (logs / f"{key}.err").read_text()
        assert p.returncode == 0, f"{cmd}\n{out[-2000:]}\n{err[-3000:]}"
        return subprocess.CompletedProcess(cmd, p.returncode, out, err)

    try:
        if with_hf:  # the longest: a three-step smoke fine-tune on a hand-written split
            start("finetune", venv_bin / "tea-finetune", "preset=smoke", "name=x", f"data.root_dir={split}",
                  "data.heldout_ids=[mountain_1]", "data.max_frames_per_episode=2", "trainer.max_steps=3",
                  "model.tiny_image_size=128", "eval.max_frames=1", "eval.examples=0",
                  "eval.segmenter.points_per_side=4")
        start("job", venv_bin / "tea-run", "--cfg", "job")
        start("help", venv_bin / "tea-run", "--help")
        # the report commands from the wheel, on copies of a finished run folder
        start("tables", venv_bin / "tea-report", "tables", run, "--out", tmp_path / "tables")
        start("figures", venv_bin / "tea-report", "figures", run, "--out", tmp_path / "figures")
        start("html", venv_bin / "tea-report", "html", run_html, "--no-frames")
        start("case_study", venv_bin / "tea-report", "case-study", run, "--all-steps", "--cases", "2", "--out",
              tmp_path / "cs.png")
        start("finetune_job", venv_bin / "tea-finetune", "preset=smoke", "name=x", "--cfg", "job")

        out = done("job").stdout
        assert out.startswith("name: ") and "tau_a: 0.02" in out and "objective: SR" in out
        helptext = done("help").stdout
        assert "Common commands" in helptext and "finetune/" not in helptext
        tables = done("tables").stdout
        assert "TEA-AgriVLN" in tables and any((tmp_path / "tables").iterdir())
        done("figures")
        assert {"by_scene.png", "alarm_rates.png"} <= {f.name for f in (tmp_path / "figures").iterdir()}
        done("html")
        assert (run_html / "report" / "index.html").stat().st_size > 1000
        done("case_study")
        assert (tmp_path / "cs.png").stat().st_size > 10_000

        # tea-finetune from the wheel: composition, then (with the [hf] extra) the smoke fine-tune
        ft = done("finetune_job").stdout
        assert "init: tiny_random" in ft and "max_steps: 30" in ft
        if not with_hf:
            pytest.skip("transformers is not installed (the [hf] extra): the fine-tuning run itself is not tried")
        r = done("finetune", timeout=600)
    finally:
        for _, p in jobs.values():  # a failed check leaves no process behind
            if p.poll() is None:
                p.kill()
                p.wait()
    ck = tmp_path / "checkpoints" / "x"
    assert (ck / "model.safetensors").is_file() and (ck / "metrics.json").is_file()
    assert "loss=" in r.stderr and "loss: first" in (ck / "finetune.log").read_text()


def test_help_lists_run_groups_every_mode_and_the_selection_keys(run_py_help):
    """`python run.py --help`: run.py's groups and options only (not the fine-tuning app's), every mode,
    dataset.limit and shard; every option of every group folder is named (the text cannot go stale)."""
    text = run_py_help
    assert "finetune" not in text.split("Common commands")[0]
    for word in ("online", "reference", "closed_loop", "dataset.limit", "shard=", "tea-finetune", "tea-merge"):
        assert word in text, word
    for group in sorted(d for d in (ROOT / "conf").iterdir() if d.is_dir() and d.name not in ("hydra", "finetune")):
        line = next((ln for ln in text.splitlines() if ln.strip().startswith(group.name + " ")), None)
        assert line is not None, f"group {group.name} not in --help"
        for option in sorted(f.stem for f in group.glob("*.yaml")):
            assert option in line, f"{group.name}={option} not in --help"
