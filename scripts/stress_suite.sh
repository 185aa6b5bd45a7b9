#!/usr/bin/env bash
# The README's test command N times, in fresh venvs made from clean clones, with every core otherwise busy: one
# busy loop per core, each in a session (a scheduler autogroup) of its own, so they compete with the suite as other
# users' jobs would. With --parallel P, P clones (each with its own fresh venv and TMPDIR) take runs from one queue,
# each in a session of its own: the suite then competes with the busy loops and with P-1 other suites, a heavier
# load than one suite beside the loops. Each run's result and times go to LOG_DIR/runs.tsv, its output to
# LOG_DIR/run-K.log. Stops after N runs, or at --until HH:MM (UTC) before starting a run that could not finish.
# Hand-written: a job queue of whole pytest sessions in separate clones is not what pytest-xdist or GNU parallel do.
# usage: scripts/stress_suite.sh N [LOG_DIR] [--until HH:MM] [--minutes-per-run M] [--parallel P]
set -euo pipefail
n=${1:?usage: scripts/stress_suite.sh N [LOG_DIR] [--until HH:MM] [--minutes-per-run M] [--parallel P]}
log=${2:-/tmp/tea-stress}
shift $(( $# >= 2 ? 2 : 1 ))
until_hm="" per_run=15 parallel=1
while [ $# -gt 0 ]; do
  case "$1" in
    --until) until_hm=$2; shift 2 ;;
    --minutes-per-run) per_run=$2; shift 2 ;;
    --parallel) parallel=$2; shift 2 ;;
    *) echo "stress_suite: unknown option $1" >&2; exit 2 ;;
  esac
done
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d /tmp/tea-stress-clone.XXXXXX)"
mkdir -p "$log"
log="$(cd "$log" && pwd)"
setup() { git clone -q "$repo" "$work/tea-$1" && mkdir -p "$work/tmp-$1" && cd "$work/tea-$1" &&
  python3 -m venv .venv && .venv/bin/pip install -q -c constraints.txt -e ".[dev]"; }
installs=()
for s in $(seq "$parallel"); do setup "$s" & installs+=($!); done
for p in "${installs[@]}"; do wait "$p"; done
busy=()
stop_all() { for p in "${busy[@]}"; do kill -- "-$p" 2>/dev/null || true; done; }
trap stop_all EXIT
for _ in $(seq "$(nproc)"); do
  setsid bash -c 'while :; do :; done' & busy+=($!)
done
commit=$(git -C "$work/tea-1" rev-parse --short HEAD)
printf "run\tslot\trc\twall_s\tstart_utc\tresult\tcommit\n" > "$log/runs.tsv"
echo 0 > "$work/next"
slot() {  # takes run numbers from the shared counter until N are taken or --until is near
  local s=$1 k left t0 rc start
  cd "$work/tea-$s"
  while :; do
    k=$(flock "$work/next" bash -c 'k=$(( $(cat "$1") + 1 )); echo "$k" > "$1"; echo "$k"' _ "$work/next")
    [ "$k" -le "$n" ] || return 0
    if [ -n "$until_hm" ]; then
      left=$(( $(date -u -d "$until_hm" +%s) - $(date -u +%s) ))
      if [ "$left" -lt $(( per_run * 60 )) ]; then echo "stress_suite: slot $s stops before run $k (--until $until_hm)"; return 0; fi
    fi
    t0=$(date +%s) start=$(date -u +%H:%M:%S)
    set +e
    TMPDIR="$work/tmp-$s" .venv/bin/python -m pytest -q -p no:cacheprovider --durations=15 > "$log/run-$k.log" 2>&1
    rc=$?
    set -e
    flock "$log/runs.tsv" printf "%s\t%s\t%s\t%s\t%s\t%s\t%s\n" "$k" "$s" "$rc" "$(( $(date +%s) - t0 ))" "$start" \
      "$(tail -1 "$log/run-$k.log")" "$commit" >> "$log/runs.tsv"
    echo "run $k (slot $s): rc=$rc $(tail -1 "$log/run-$k.log")"
  done
}
export -f slot
export work log n until_hm per_run commit
slots=()
for s in $(seq "$parallel"); do
  setsid bash -c 'slot "$1"' _ "$s" & slots+=($!)
done
busy+=("${slots[@]}")
for p in "${slots[@]}"; do wait "$p" || true; done
awk -F'\t' 'NR > 1 { total++; if ($3 == 0) ok++ } END { printf "stress_suite: %d of %d runs passed\n", ok, total }' "$log/runs.tsv"
