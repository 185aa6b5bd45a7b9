"""``tea-report verify RUN_DIR [--data ROOT]``: recompute what a run folder's numbers rest on and say what differs.

Checks, each against what the run recorded (run.json, manifest.json, the episode folders):
  prompts     each prompt's SHA-256 now vs run.json's ``prompt_hashes``
  data        the split's content digest (labels, frames, ground truth; every byte hashed again, no cache) vs
              manifest.json's, episode by episode
  scores      every finished episode scored again from its predict.json (and STL.json / log.json) and the
              dataset's labels, vs its evaluate.json
  summary     summary.json's count, SR, NE and ISR vs the mean of the evaluate.json files
Exit 0 when everything matches, 1 when anything differs (each difference on its own line, naming the episode or
the file), 2 when RUN_DIR is not a run folder.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

from tea.data.a2a import load_dataset
from tea.score.protocol import aggregate, get_protocol
from tea.eval.results import (
    EVALUATE_FILE,
    RunFileError,
    finished_episode_ids,
    read_evaluate,
    same_json,
    score_episode_dir,
)
from tea.core.types import EpisodeResult
from tea.data.digest import split_digest
from tea.report.episodes import dataset_root
from tea.runtime.manifest import read_manifest
from tea.runtime.run_folder import prompt_hashes

SCORE_KEYS = ("SR", "NE", "ISR", "type", "stop_t", "path_length", "label_stop_time")


def check_prompts(run: dict[str, Any]) -> list[str]:
    recorded = run.get("prompt_hashes") or {}
    now = prompt_hashes()
    return [f"prompt {name}: recorded {str(recorded.get(name))[:12]}, now {str(now.get(name))[:12]}"
            for name in sorted(set(recorded) | set(now)) if recorded.get(name) != now.get(name)]


def check_data(manifest: dict[str, Any], root: Path) -> list[str]:
    data = manifest.get("data") or {}
    recorded = data.get("episodes") or {}
    now = split_digest(root, recorded, cache=None)
    out = [f"episode {eid}: its data (labels / frames) changed since the run (digest {d[:12]} -> "
           f"{now['episodes'].get(eid, '')[:12]})" for eid, d in sorted(recorded.items()) if now["episodes"].get(eid) != d]
    rec_root = data.get("root_files") or {}
    out += [f"split file {name}: changed since the run" for name in sorted(set(rec_root) | set(now["root_files"]))
            if rec_root.get(name) != now["root_files"].get(name)]
    if not out and data.get("digest") != now["digest"]:
        out.append(f"split digest: recorded {str(data.get('digest'))[:12]}, now {now['digest'][:12]}")
    return out


def check_scores(run_dir: Path, root: Path, protocol: str) -> tuple[list[str], list[dict[str, Any]]]:
    """(differences, the evaluate.json records read)."""
    ids = finished_episode_ids(run_dir)
    dataset = load_dataset(root, ids=ids, on_error="skip")
    by_id = {ep.episode_id: ep for ep in dataset.episodes}
    out = [f"episode {e.path.name}: cannot be loaded from the dataset ({e.reason})" for e in dataset.errors]
    records = []
    for eid in ids:
        ep_dir = run_dir / eid
        try:
            recorded = read_evaluate(ep_dir / EVALUATE_FILE)
        except RunFileError as e:
            out.append(f"episode {eid}: {e}")
            continue
        records.append(recorded)
        ep = by_id.get(eid)
        if ep is None:
            if not any(f"episode {eid}:" in line for line in out):
                out.append(f"episode {eid}: not in the dataset at {root}")
            continue
        try:
            now = score_episode_dir(ep, ep_dir, get_protocol(protocol), write=False).to_json()
        except RunFileError as e:
            out.append(f"episode {eid}: {e.path.name}: {e.reason}")
            continue
        diff = [f"{k} {recorded.get(k)!r} -> {now[k]!r}" for k in SCORE_KEYS if not same_json(recorded.get(k), now[k])]
        if diff:
            out.append(f"episode {eid}: its evaluate.json differs from a rescoring of its predict.json: "
                       + "; ".join(diff))
    return out, records


def check_summary(run_dir: Path, records: list[dict[str, Any]]) -> list[str]:
    p = run_dir / "summary.json"
    if not p.is_file():
        return []
    summary = json.loads(p.read_text(encoding="utf-8"))
    agg = aggregate([EpisodeResult.from_json(r) for r in records])
    return [f"summary.json {k}: {summary.get(k)!r}, the evaluate.json files give {agg[k]!r}"
            for k in ("count", "SR", "NE", "ISR") if not same_json(summary.get(k), agg[k])]


def verify(run_dir: Path | str, data_root: Path | str | None = None) -> tuple[list[str], list[str]]:
    """(what was checked, the differences) for one run folder."""
    run_dir = Path(run_dir)
    run = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
    manifest = read_manifest(run_dir)
    diffs = check_prompts(run)
    checked = [f"prompts: {len(run.get('prompt_hashes') or {})} hashes"]
    root = Path(data_root) if data_root else None
    if root is None and manifest and (manifest.get("data") or {}).get("root"):
        root = Path(manifest["data"]["root"])
    if root is None or not root.is_dir():
        root = dataset_root(run_dir)
    if root is None or not root.is_dir():
        diffs.append("dataset: not found (give it with --data ROOT): data and scores not checked")
        return checked, diffs
    if manifest and manifest.get("data"):
        diffs += check_data(manifest, root)
        checked.append(f"data: {len(manifest['data'].get('episodes') or {})} episodes' digests at {root}")
    else:
        checked.append("data: no manifest.json (a run from before manifests): the split digest is not checked")
    if run.get("mode") == "closed_loop":
        checked.append("scores: a closed-loop run is scored by the simulator, not rescored here")
        return checked, diffs
    score_diffs, records = check_scores(run_dir, root, str(run.get("protocol") or "a2a"))
    diffs += score_diffs
    checked.append(f"scores: {len(records)} episodes rescored from predict.json")
    if (json.loads((run_dir / "summary.json").read_text()).get("scope", "folder") if (run_dir / "summary.json").is_file()
            else "folder") == "folder":
        diffs += check_summary(run_dir, records)
        checked.append("summary: count, SR, NE, ISR")
    return checked, diffs


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.verify") -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--data", type=Path, help="the dataset root (default: the one the run recorded)")
    a = ap.parse_args(argv)
    if not (a.run_dir / "run.json").is_file():
        print(f"{a.run_dir}: not a run folder (no run.json)", file=sys.stderr)
        return 2
    checked, diffs = verify(a.run_dir, a.data)
    for line in checked:
        print(f"checked {line}")
    for line in diffs:
        print(f"DIFFERS {line}")
    print(f"{a.run_dir}: " + (f"{len(diffs)} difference(s)" if diffs else "everything matches"))
    return 1 if diffs else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
