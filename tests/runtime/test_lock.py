"""One run folder, one writer (issue 9, case 4): the lock refuses a second process with the holder's PID; the
stale-temp cleanup removes only temps whose owner is dead, atomic-write temps included."""

import os
import subprocess
import sys
import time

import pytest

from tea.core.errors import RunFolderBusy
from tea.core.temps import owner_pid, remove_stale_temps
from tea.runtime.lock import RunLock


def dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_owner_pid_reads_every_temp_name():
    assert owner_pid(".farm_1.tmp-1234-5678") == 1234  # episode folder (tea.run)
    assert owner_pid(".summary.json.1234.99.tmp") == 1234  # atomic text write (tea.core.jsonio)
    assert owner_pid(".synth_v2_e2_s0_abc.tmp-77") == 77  # generator folder
    assert owner_pid("farm_1") is None and owner_pid("run.json") is None


def test_cleanup_removes_only_dead_owners_temps(tmp_path):
    dead, live = dead_pid(), os.getpid()
    (tmp_path / f".farm_1.tmp-{dead}-1").mkdir()
    (tmp_path / f".farm_2.tmp-{live}-1").mkdir()  # a live writer's episode in progress
    (tmp_path / f".run.json.{dead}.7.tmp").write_text("x")  # missed by the old cleanup
    (tmp_path / f".config.yaml.{live}.7.tmp").write_text("x")
    (tmp_path / "farm_3").mkdir()
    (tmp_path / "farm_3" / f".predict.json.{dead}.1.tmp").write_text("x")
    gone = {p.name for p in remove_stale_temps(tmp_path)}
    assert gone == {f".farm_1.tmp-{dead}-1", f".run.json.{dead}.7.tmp", f".predict.json.{dead}.1.tmp"}
    assert (tmp_path / f".farm_2.tmp-{live}-1").exists() and (tmp_path / f".config.yaml.{live}.7.tmp").exists()


def test_second_process_is_refused_with_the_holders_pid(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from tea.runtime.lock import RunLock; RunLock(sys.argv[1]).acquire(); "
         "print('locked', flush=True); time.sleep(60)", str(tmp_path)],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": os.getcwd()})
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(RunFolderBusy, match=f"process {holder.pid}"):
            RunLock(tmp_path).acquire()
    finally:
        holder.kill()
        holder.wait()
    t0 = time.time()
    lock = RunLock(tmp_path).acquire()  # the kernel released the dead holder's lock: no stale lock file problem
    assert lock.holder() == os.getpid()
    lock.release()
    assert time.time() - t0 < 5


def test_runner_on_a_locked_folder_is_refused_before_touching_it(tmp_path):
    from tests.runtime.test_config import compose_cfg
    from tea.runtime.runner import Runner

    out = tmp_path / "run"
    (out / f".farm_1.tmp-{os.getpid()}-1").mkdir(parents=True)
    lock = RunLock(out).acquire()
    try:
        runner = Runner(compose_cfg(f"out_dir={out}", "experiment=fixed", "dataset=a2a", f"dataset.root={tmp_path}",
                                    "progress=false"))
        runner.preflight = lambda: type("D", (), {"episodes": [], "errors": []})()  # no split generation needed
        with pytest.raises(RunFolderBusy, match=str(os.getpid())):
            runner.run()
    finally:
        lock.release()
    assert sorted(p.name for p in out.iterdir()) == [".farm_1.tmp-%d-1" % os.getpid(), ".run.lock"]
