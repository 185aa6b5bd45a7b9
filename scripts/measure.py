"""Run a command and sample its whole process tree: wall time, CPU seconds, resident memory over time, the box's load.

    python scripts/measure.py [--every 2] [--csv samples.csv] -- COMMAND ...

For shared boxes: the CPU seconds (summed over every process of the command's session, pool workers included,
even those a forkserver starts) say what the work costs; the wall time says what it took beside the other jobs,
whose weight the load average shows. RSS is the sum over the tree at each sample (peak and the last samples
printed, so flat memory is visible). Linux only (reads /proc); written here because the only library for it
(psutil) is not a dependency of the project.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import time
from pathlib import Path

_TICK = os.sysconf("SC_CLK_TCK")
_PAGE = os.sysconf("SC_PAGE_SIZE")


def _tree(session: int) -> dict[int, tuple[float, int]]:
    """pid -> (cpu seconds, rss bytes) of every live process in ``session``."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        f = stat[stat.rindex(")") + 2 :].split()
        if int(f[3]) != session:  # field 6 (session id), counted from the state field (3)
            continue
        out[int(d)] = ((int(f[11]) + int(f[12])) / _TICK, int(f[21]) * _PAGE)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--every", type=float, default=2.0, help="seconds between samples")
    ap.add_argument("--csv", type=Path, help="write the samples (t, rss_mb, cpu_s, load1, processes)")
    ap.add_argument("cmd", nargs=argparse.REMAINDER)
    a = ap.parse_args(argv)
    cmd = a.cmd[1:] if a.cmd[:1] == ["--"] else a.cmd
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, start_new_session=True)
    cpu_of: dict[int, float] = {}
    rows = []
    while True:
        done = proc.poll() is not None
        tree = _tree(proc.pid)
        for pid, (cpu, _) in tree.items():
            cpu_of[pid] = max(cpu_of.get(pid, 0.0), cpu)
        rss = sum(r for _, r in tree.values())
        load = os.getloadavg()[0]
        rows.append((round(time.perf_counter() - t0, 1), round(rss / 2**20, 1), round(sum(cpu_of.values()), 1),
                     load, len(tree)))
        if done:
            break
        time.sleep(a.every)
    wall = time.perf_counter() - t0
    if a.csv:
        with open(a.csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t_s", "rss_mb", "cpu_s", "load1", "processes"])
            w.writerows(rows)
    live = [r for r in rows if r[4]]
    peak = max((r[1] for r in live), default=0.0)
    loads = [r[3] for r in rows]
    n = len(live)
    quart = [live[min(n - 1, int(q * n))][1] for q in (0.25, 0.5, 0.75)] if n else []
    print(f"measure: rc={proc.returncode} wall={wall:.1f}s cpu={rows[-1][2]:.1f}s (sampled every {a.every:g}s; "
          f"a process's last {a.every:g}s may be missed) peak_rss={peak:.0f}MB rss_at_25/50/75%={quart} "
          f"load1 mean={sum(loads) / len(loads):.1f} min={min(loads):.1f} max={max(loads):.1f} "
          f"on {os.cpu_count()} cores", file=sys.stderr)
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
