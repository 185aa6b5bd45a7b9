"""Join the shard folders of one run (``shard=i/n``) into one run folder: ``python -m tea.runtime.merge OUT RUN_DIR...``
(console script ``tea-merge``).

Finished episode folders are hard-linked (``--copy``: copied) into ``OUT/<episode id>/``; OUT gets the shards'
config (``shard: null``), a run.json naming the merged folders, errors.json, and the summary.json an unsharded run
of the same config computes. Refused (exit 2): OUT among the inputs; shards of different config hashes, selections
or shard counts; two folders of one shard; a shard that ran other ids than its part; an episode finished twice or
written by another config. An episode that does not re-derive (``results.trusted_episode``) is left out with a
warning and counts as missing, as do those no shard finished: rerun the missing shard and merge again.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import shutil
import sys
from pathlib import Path
from typing import Any, Sequence

from hydra.experimental.callback import Callback
from omegaconf import OmegaConf

from tea.core.jsonio import atomic_write_json, atomic_write_text, read_json
from tea.core.records import RunSummary, error_rows
from tea.eval import results
from tea.score.protocol import get_protocol
from tea.core.errors import FatalError
from tea.runtime.build import label_loader, load_dataset
from tea.runtime.console import print_summary
from tea.runtime.run_folder import CONFIG_YAML, RUN_JSON, check_target
from tea.runtime.shard import (SELECTION_KEYS, dataset_ids, ids_digest, load_error_rows, parse_shard,
                               selection_record, selection_settings, shard_ids)

log = logging.getLogger("tea.runtime.merge")

ERRORS_JSON = "errors.json"


class MergeError(ValueError):
    """The folders cannot be merged; the message says which and why."""


def _read_json(path: Path) -> Any:
    return read_json(path, lambda p, why: MergeError(
        f"{p}: {why}" + (" (not a run folder written by tea)" if why == "missing file" else "")))


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:  # another file system, or links not allowed: copy
        shutil.copy2(src, dst)


def check_runs(run_dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """Each folder's run.json, after checking that they are shards of one run (else ``MergeError``)."""
    if not run_dirs:
        raise MergeError("no run folders to merge")
    infos = []
    for d in run_dirs:
        if not d.is_dir():
            raise MergeError(f"{d}: not a folder")
        info = _read_json(d / RUN_JSON)
        if not isinstance(info, dict) or "config_hash" not in info:
            raise MergeError(f"{d / RUN_JSON}: no config_hash")
        infos.append(info)
    hashes = {info["config_hash"] for info in infos}
    if len(hashes) > 1:
        listing = "; ".join(f"{d}: {info['config_hash']}" for d, info in zip(run_dirs, infos))
        raise MergeError(f"refusing to merge runs of different configs (config hashes differ: {listing}); "
                         "only shards of one run can be merged")
    specs: dict[tuple[int, int], Path] = {}
    counts = set()
    for d, info in zip(run_dirs, infos):
        try:
            spec = parse_shard(info.get("shard"))
        except ValueError as e:
            raise MergeError(f"{d / RUN_JSON}: {e}") from None
        if spec is None:
            continue
        if spec in specs:
            raise MergeError(f"{specs[spec]} and {d} are both shard {spec[0]}/{spec[1]}")
        specs[spec] = d
        counts.add(spec[1])
    if len(counts) > 1:
        raise MergeError(f"shards of different shard counts ({', '.join(f'n={n}' for n in sorted(counts))}); "
                         "merge the shards of one split")
    settings = [_selection(d, info) for d, info in zip(run_dirs, infos)]
    for key in SELECTION_KEYS:
        values = {json.dumps(s[key]) for s in settings}
        if len(values) > 1:
            listing = ", ".join(f"{s[key]!r} in {d.name}" for d, s in zip(run_dirs, settings))
            raise MergeError(f"refusing to merge shards of different selections (dataset.{key}: {listing}); "
                             "only shards of one run can be merged")
    return infos


def _selection(d: Path, info: dict[str, Any]) -> dict[str, Any]:
    """A shard's selection settings: its run.json's ``selection`` (else, from before it was recorded, its
    config.yaml's dataset node)."""
    sel = info.get("selection")
    if isinstance(sel, dict) and all(k in sel for k in SELECTION_KEYS):
        return selection_settings(sel)
    try:
        node = OmegaConf.to_container(OmegaConf.load(d / CONFIG_YAML)).get("dataset")
    except Exception as e:  # a missing or broken config.yaml: the shard cannot say what it selected
        raise MergeError(f"{d / CONFIG_YAML}: unreadable ({type(e).__name__}): the shard's selection is unknown") from None
    return selection_settings(node if isinstance(node, dict) else {})


def _check_assignment(d: Path, info: dict[str, Any], all_ids: list[str]) -> set[str] | None:
    """The ids shard ``d`` was assigned within the full selection (None: not a shard); refuses a shard whose
    recorded ids are not that part of the selection (it ran over another dataset or selection)."""
    spec = parse_shard(info.get("shard"))
    if spec is None:
        return None
    expected = shard_ids(all_ids, *spec)
    sel = info.get("selection")
    if isinstance(sel, dict) and sel.get("ids_digest") is not None and sel["ids_digest"] != ids_digest(expected):
        raise MergeError(f"{d} ran {sel.get('episodes')} episode(s) that are not shard {spec[0]}/{spec[1]} of the "
                         f"selection ({len(expected)} episodes): its dataset or selection differs from the others'")
    return set(expected)


def merge_runs(
    out: Path | str,
    run_dirs: Sequence[Path | str],
    copy: bool = False,
    data_root: str | None = None,
    quiet: bool = False,
) -> dict[str, Any]:
    """Merge shard folders into ``out``; returns the summary written to ``out/summary.json``."""
    out = Path(out)
    dirs = [Path(d) for d in run_dirs]
    if any(d.resolve() == out.resolve() for d in dirs):  # its run.json / errors.json would be overwritten
        raise MergeError(f"{out} is also one of the folders to merge: merge into another folder "
                         f"(e.g. the shards' parent: tea-merge results/<name> results/<name>/shard-*)")
    try:
        check_target(out)  # the shards' parent holds shard folders only; any other folder must be new or empty
    except FatalError as e:
        raise MergeError(str(e)) from None
    infos = check_runs(dirs)
    h = infos[0]["config_hash"]
    if (out / RUN_JSON).is_file():
        old = _read_json(out / RUN_JSON)
        if isinstance(old, dict) and old.get("config_hash") != h:
            raise MergeError(f"{out} holds a run of a different config (hash {old.get('config_hash')} != {h})")

    try:
        cfg = OmegaConf.load(dirs[0] / CONFIG_YAML)
    except (OSError, ValueError) as e:
        raise MergeError(f"{dirs[0] / CONFIG_YAML}: unreadable: {e}") from None
    cfg.shard = None
    if data_root is not None:
        cfg.dataset.root = data_root
    dataset = load_dataset(cfg)  # the full selection, as the unsharded run sees it
    protocol = get_protocol(cfg.protocol)
    labels = {ep.episode_id: ep for ep in dataset.episodes}
    all_ids = dataset_ids(dataset)

    # which folder finished which episode: each at most once, and only what re-derives (results.trusted_episode)
    owner: dict[str, Path] = {}
    for d, info in zip(dirs, infos):
        assigned = _check_assignment(d, info, all_ids)
        for eid in results.finished_episode_ids(d):
            if eid not in labels or (assigned is not None and eid not in assigned):
                print(f"tea-merge: warning: {d / eid} is not an episode of this shard's selection: not merged",
                      file=sys.stderr)
                continue
            try:
                results.trusted_episode(d, eid, labels[eid], protocol, h, cfg.get("mode") == "closed_loop")
            except results.ForeignEpisode as e:
                raise MergeError(f"episode {eid} in {d} was {e.reason}") from None
            except results.UntrustedEpisode as e:
                print(f"tea-merge: warning: {eid} in {d} not merged (counts as missing; rerun its shard): {e}",
                      file=sys.stderr)
                continue
            if eid in owner:
                raise MergeError(f"episode {eid} is finished in both {owner[eid]} and {d}")
            owner[eid] = d

    out.mkdir(parents=True, exist_ok=True)
    fn = shutil.copy2 if copy else _link_or_copy
    for eid, src in sorted(owner.items()):
        dst = out / eid
        if dst.exists():
            if (dst / "evaluate.json").is_file() and \
                    (dst / "evaluate.json").read_bytes() == (src / eid / "evaluate.json").read_bytes():
                continue  # merged before
            raise MergeError(f"{dst} exists and differs from {src / eid}; merge into an empty folder")
        tmp = out / f".{eid}.tmp-merge-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(src / eid, tmp, copy_function=fn)
        os.replace(tmp, dst)  # as in a run: an episode folder appears whole or not at all

    errors = load_error_rows(dataset)  # broken episodes, reported once, in dataset order, as the unsharded run does
    interrupted = False
    for d in dirs:
        if (d / ERRORS_JSON).is_file():
            errs = _read_json(d / ERRORS_JSON)
            rows = error_rows([e for e in errs if isinstance(e, dict)]) if isinstance(errs, list) else []
            errors += [e.to_json() for e in rows if e.kind != "data"]
        if (d / results.SUMMARY_FILE).is_file():
            s = _read_json(d / results.SUMMARY_FILE)
            interrupted |= isinstance(s, dict) and bool(RunSummary.from_json(s).interrupted)

    first = infos[0]
    summary, scored = results.run_summary(
        out, dataset.episodes, protocol, errors,
        context={"name": cfg.get("name"), "agent": first.get("agent"), "models": first.get("models", {}),
                 "stand_in": bool(first.get("stand_in")), "mode": cfg.get("mode")},
        interrupted=interrupted, config_hash=h, labels=label_loader(cfg, dataset.root),
    )

    atomic_write_text(out / CONFIG_YAML, OmegaConf.to_yaml(cfg))
    atomic_write_json(out / RUN_JSON, {**first, "shard": None, "selection": selection_record(cfg.dataset, dataset),
                                       "merged_from": [str(d) for d in dirs],
                                       "merged_shards": sorted(str(i.get("shard")) for i in infos)})
    atomic_write_json(out / ERRORS_JSON, errors)
    results.write_summary(out, summary)
    if not quiet:
        n = {parse_shard(i.get("shard"))[1] for i in infos if i.get("shard")}
        if n and len(infos) < next(iter(n)):
            print(f"note: {len(infos)} of {next(iter(n))} shards merged; the others' episodes count as missing")
        extra = summary["count"] - summary["selection"]["finished"]
        if extra > 0:  # e.g. the README's `tea-merge results/<name> results/<name>/shard-*` over an earlier run
            print(f"note: {out} also holds {extra} finished episode(s) outside the shards' selection: its "
                  f"summary.json covers all {summary['count']} (the folder's rule, see README)")
        print_summary(summary, scored, out)
    return summary


_SHARD_DIR = re.compile(r"shard-(\d+)-of-(\d+)")


def complete_shard_sets(sweep_dir: Path | str) -> list[tuple[Path, list[Path]]]:
    """(job folder, its shard folders) for every folder under ``sweep_dir`` holding all n shard folders
    ``shard-<i>-of-<n>`` of one n, each with a run.json; the shards of one multirun job share its folder."""
    found: dict[Path, dict[int, dict[int, Path]]] = {}
    for run_json in Path(sweep_dir).rglob(RUN_JSON):
        m = _SHARD_DIR.fullmatch(run_json.parent.name)
        if m:
            found.setdefault(run_json.parent.parent, {}).setdefault(int(m.group(2)), {})[int(m.group(1))] = \
                run_json.parent
    sets = []
    for parent, by_n in sorted(found.items()):
        for n, shards in sorted(by_n.items()):
            if sorted(shards) == list(range(n)):
                sets.append((parent, [shards[i] for i in range(n)]))
    return sets


class MergeShards(Callback):
    """Hydra callback (``conf/config.yaml``): at the end of a multirun, each job folder whose shards (``shard=i/n``,
    e.g. from ``shards=N``) all ran gets the merged run (``merge_runs`` into the shards' parent folder, as
    ``tea-merge`` does); one console line per merge. A job folder with shards missing is left for ``tea-merge``
    after they are rerun. A merge that is refused is a warning: the shard folders are intact either way."""

    def on_multirun_end(self, config, **kwargs: Any) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        for parent, shards in complete_shard_sets(sweep_dir):
            try:
                s = merge_runs(parent, shards, quiet=True)
            except (MergeError, OSError, ValueError) as e:
                log.warning("merging the %d shards of %s: %s (merge them with tea-merge)", len(shards), parent, e)
                continue
            figures = "  ".join(f"{k} {s[k]:.3f}" if isinstance(s.get(k), (int, float)) else f"{k} -"
                                for k in ("SR", "NE", "ISR"))
            print(f"merged {len(shards)} shards: {figures}  ({s.get('count')} episodes, {s.get('missing', 0)} "
                  f"missing) -> {parent}", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tea-merge", description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="the merged run folder (created; may be the parent of the shard folders)")
    ap.add_argument("run_dirs", nargs="+", help="shard folders (results/<name>/shard-<i>-of-<n>)")
    ap.add_argument("--copy", action="store_true", help="copy episode folders instead of hard-linking them")
    ap.add_argument("--data-root", help="the dataset root on this machine, if it moved since the shards ran")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors")
    a = ap.parse_args(argv)
    try:
        merge_runs(a.out, a.run_dirs, copy=a.copy, data_root=a.data_root, quiet=a.quiet)
    except MergeError as e:  # a usage mistake, found before anything is written
        print(f"tea-merge: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a read-only or full disk under OUT: one line naming the path
        print(f"tea-merge: cannot write {e.filename or a.out}: {e.strerror or e} (the shards are untouched; merge "
              "again once it is writable)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
