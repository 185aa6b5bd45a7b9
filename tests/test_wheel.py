"""The wheel ships the configs (conf/ as the package tea.conf): build it, install it into a fresh venv and run
`tea-run --cfg job` from a folder outside the repository."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_wheel_install_runs_tea_run_outside_the_repo(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(ROOT / "tea", src / "tea", ignore=ignore)
    shutil.copytree(ROOT / "conf", src / "conf", ignore=ignore)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PIP_REQUIRE_VIRTUALENV")}
    env["PIP_NO_INDEX"] = "1"  # nothing is downloaded: build with the installed setuptools, install without deps

    def sh(*cmd, cwd=tmp_path):
        p = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, f"{cmd}\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}"
        return p.stdout

    sh(sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", tmp_path / "dist", "./src")
    wheel = next((tmp_path / "dist").glob("tea_agrivln-*.whl"))
    import zipfile

    names = zipfile.ZipFile(wheel).namelist()
    assert "tea/conf/config.yaml" in names and "tea/conf/hydra/help/tea.yaml" in names
    assert "tea/conf/sweep/alarm_thresholds.yaml" in names and "tea/prompts/classify_system.txt" in names
    # --system-site-packages: torch & co. come from the machine; the wheel itself goes into the venv
    # (--without-pip and the outer pip's --python: the venv needs no pip of its own, which saves most of its cost)
    sh(sys.executable, "-m", "venv", "--without-pip", "--system-site-packages", tmp_path / "venv")
    venv_bin = tmp_path / "venv" / "bin"
    sh(sys.executable, "-m", "pip", "--python", venv_bin / "python", "install", "-q", "--no-deps", "--force-reinstall", wheel)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = sh(venv_bin / "python", "-c", "import tea; print(tea.__file__)", cwd=elsewhere)
    assert str(tmp_path / "venv") in where  # the wheel's copy, not the checkout
    out = sh(venv_bin / "tea-run", "--cfg", "job", cwd=elsewhere)
    assert out.startswith("name: ") and "tau_a: 0.02" in out and "objective: SR" in out
    assert "Common commands" in sh(venv_bin / "tea-run", "--help", cwd=elsewhere)
