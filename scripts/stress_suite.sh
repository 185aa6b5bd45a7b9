#!/usr/bin/env bash
# The README's test command N times in a row, in a fresh venv made from a clean clone, with every core otherwise
# busy: one busy loop per core, each in a session (a scheduler autogroup) of its own, so they compete with the
# suite as other users' jobs would. Each run's result and wall time go to LOG_DIR/runs.tsv, its output to
# LOG_DIR/run-K.log. Stops after N runs, or at --until HH:MM (UTC) before starting a run that could not finish.
# usage: scripts/stress_suite.sh N [LOG_DIR] [--until HH:MM] [--minutes-per-run M]
set -euo pipefail
n=${1:?usage: scripts/stress_suite.sh N [LOG_DIR] [--until HH:MM] [--minutes-per-run M]}
log=${2:-/tmp/tea-stress}
shift $(( $# >= 2 ? 2 : 1 ))
until_hm="" per_run=15
while [ $# -gt 0 ]; do
  case "$1" in
    --until) until_hm=$2; shift 2 ;;
    --minutes-per-run) per_run=$2; shift 2 ;;
    *) echo "stress_suite: unknown option $1" >&2; exit 2 ;;
  esac
done
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d /tmp/tea-stress-clone.XXXXXX)"
mkdir -p "$log"
git clone -q "$repo" "$work/tea"
cd "$work/tea"
python3 -m venv .venv
.venv/bin/pip install -q -c constraints.txt -e ".[dev]"
busy=()
stop_busy() { for p in "${busy[@]}"; do kill -- "-$p" 2>/dev/null || true; done; }
trap stop_busy EXIT
for _ in $(seq "$(nproc)"); do
  setsid bash -c 'while :; do :; done' & busy+=($!)
done
printf "run\trc\twall_s\tresult\tcommit\n" > "$log/runs.tsv"
commit=$(git rev-parse --short HEAD)
for k in $(seq "$n"); do
  if [ -n "$until_hm" ]; then
    left=$(( $(date -u -d "$until_hm" +%s) - $(date -u +%s) ))
    if [ "$left" -lt $(( per_run * 60 )) ]; then echo "stress_suite: stopping before run $k (--until $until_hm)"; break; fi
  fi
  t0=$(date +%s)
  set +e
  .venv/bin/python -m pytest -q -p no:cacheprovider --durations=15 > "$log/run-$k.log" 2>&1
  rc=$?
  set -e
  printf "%s\t%s\t%s\t%s\t%s\n" "$k" "$rc" "$(( $(date +%s) - t0 ))" "$(tail -1 "$log/run-$k.log")" "$commit" >> "$log/runs.tsv"
  tail -1 "$log/runs.tsv"
done
