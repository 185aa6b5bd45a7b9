"""``tea-eval DATA_ROOT RUN_DIR``: rescore a run folder with the A2A protocol (``tea.score.protocol``) and print the
paper's tables; a closed-loop folder (``mode=closed_loop``) has its simulator metrics recomputed from its
trajectories instead (``tea.eval.results.rescore_closed_loop``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Iterable, Sequence

from tea.score.protocol import BREAKDOWNS, PROTOCOLS, format_summary, format_table, get_protocol
from tea.eval.results import rescore_closed_loop, rescore_run, selection_summary_path


def _split(values: Iterable[str] | None) -> list[str] | None:
    out = [v.strip() for item in values or () for v in item.split(",") if v.strip()]
    return out or None


def _closed_loop(run_dir: Path) -> bool:
    try:
        return json.loads((run_dir / "run.json").read_text()).get("mode") == "closed_loop"
    except (OSError, ValueError, AttributeError):
        return False


def main(argv: Sequence[str] | None = None) -> int:
    """Rescore a run folder: write evaluate.json per episode and summary.json, print the tables."""
    parser = argparse.ArgumentParser(
        prog="tea-eval",
        description="Rescore a run folder (one folder per episode with predict.json, optional STL.json and "
        "log.json) against an A2A dataset with the A2A protocol. Writes evaluate.json in each episode "
        "folder and summary.json in RUN_DIR.",
    )
    parser.add_argument("data_root", help="A2A dataset root (one folder per episode)")
    parser.add_argument("run_dir", help="run folder: RUN_DIR/{episode_id}/predict.json")
    parser.add_argument("--protocol", default="a2a", help=f"one of {', '.join(sorted(PROTOCOLS))} (default a2a)")
    parser.add_argument("--ground", default=None, help="ground-category annotation file for the dataset")
    parser.add_argument("--scenes", action="append", help="only these scenes (comma-separated, repeatable)")
    parser.add_argument("--ids", action="append", help="only these episode ids (comma-separated, repeatable)")
    parser.add_argument("--by", action="append", choices=BREAKDOWNS, help="tables to print (default: all)")
    parser.add_argument("--method", default=None, help="row name in the tables (default: the run folder name)")
    parser.add_argument("--quiet", action="store_true", help="print only the headline")
    args = parser.parse_args(list(argv) if argv is not None else None)

    try:
        protocol = get_protocol(args.protocol)
    except ValueError as e:
        parser.error(str(e))
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        print(f"tea-eval: run folder not found: {run_dir}", file=sys.stderr)
        return 1
    if _closed_loop(run_dir):
        agg = rescore_closed_loop(run_dir)
        print(f"closed-loop run: {agg.get('count', 0)} episodes' metrics recomputed from trajectory.json "
              f"(SR {agg.get('SR')}, SPL {agg.get('SPL')}); wrote {run_dir / 'summary.json'}")
        return 0
    try:
        results, summary = rescore_run(
            args.data_root, run_dir, protocol, ground_file=args.ground,
            scenes=_split(args.scenes), ids=_split(args.ids),
        )
    except (OSError, ValueError) as e:
        print(f"tea-eval: {e}", file=sys.stderr)
        return 1
    print(format_summary(summary))
    if not args.quiet and results:
        method = args.method or run_dir.resolve().name
        for by in args.by or BREAKDOWNS:
            print()
            print(format_table(results, by=by, method=method))
    if summary.get("scope") == "selection":  # the folder's summary.json covers all its episodes: left as it is
        print(f"\nwrote {selection_summary_path(run_dir, summary['selection_label'])}")
        print(f"note: {run_dir / 'summary.json'} (the whole folder's) is not rewritten by a selection "
              "(--ids/--scenes): rescore without them to refresh it", file=sys.stderr)
    else:
        print(f"\nwrote {run_dir / 'summary.json'}")
    return 0 if results else 1


if __name__ == "__main__":
    sys.exit(main())
