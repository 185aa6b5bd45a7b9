#!/usr/bin/env bash
# A real one-node Ray cluster on this host, for the tests marked `cluster` (tests/cluster/) and for trying the
# tea_ray launcher by hand (docs/scaling.md):
#   eval "$(scripts/ci_ray.sh start)"   # token, `ray start --head` (2 CPUs, 100 MB object store, no dashboard),
#                                        # prints the RAY_ADDRESS / RAY_AUTH_TOKEN_PATH exports a driver needs
#   scripts/ci_ray.sh stop               # stops that cluster (idempotent)
# Private to one state folder (TEA_RAY_DIR, default /tmp/tea-ray): Ray's temp dir and the auth token
# (`ray get-auth-token --generate`, run with HOME there so a developer's ~/.ray/auth_token is never touched; the
# token is never printed). `stop` ends this cluster's process group (the daemons `ray start` left behind), not
# `ray stop`, which stops every Ray process on the host. TEA_RAY_PYTHON: the interpreter whose Ray runs it
# (default .venv/bin/python).
set -euo pipefail

STATE="${TEA_RAY_DIR:-/tmp/tea-ray}"
CPUS="${TEA_RAY_CPUS:-2}"
PY="${TEA_RAY_PYTHON:-.venv/bin/python}"
log() { echo "ci_ray: $*" >&2; }

stop() {
  [ -f "$STATE/ray.pgid" ] || return 0
  local pgid
  pgid="$(cat "$STATE/ray.pgid")"
  if [ -n "$pgid" ] && kill -0 -- "-$pgid" 2>/dev/null; then
    kill -TERM -- "-$pgid" 2>/dev/null || true
    for _ in $(seq 100); do kill -0 -- "-$pgid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL -- "-$pgid" 2>/dev/null || true
  fi
  rm -f "$STATE/ray.pgid"
  log "stopped the Ray cluster of $STATE"
}

free_port() {
  "$PY" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

start() {
  stop
  rm -rf "$STATE/tmp"
  mkdir -p "$STATE/tmp"
  export RAY_USAGE_STATS_ENABLED=0
  "$PY" -c 'import ray' 2>/dev/null || { log "ray is not installed in $PY (pip install -e '.[ray]')"; exit 1; }
  ray() { "$PY" -m ray.scripts.scripts "$@"; }
  # Ray >= 2.5x refuses to start a cluster without a token (token authentication)
  [ -s "$STATE/.ray/auth_token" ] || HOME="$STATE" ray get-auth-token --generate >/dev/null
  chmod 600 "$STATE/.ray/auth_token"
  export RAY_AUTH_TOKEN_PATH="$STATE/.ray/auth_token"
  local port
  port="$(free_port)"
  # setsid: the daemons get a process group of their own, which `stop` ends; fixed default ports (client
  # server 10001, dashboard agent 52365, ...) are replaced by free ones so a second cluster on the host can run
  setsid "$PY" -m ray.scripts.scripts start --head --node-ip-address=127.0.0.1 --port="$port" --num-cpus="$CPUS" \
    --num-gpus=0 --object-store-memory=100000000 --include-dashboard=false --dashboard-port="$(free_port)" \
    --disable-usage-stats \
    --temp-dir="$STATE/tmp" --ray-client-server-port="$(free_port)" --dashboard-agent-listen-port="$(free_port)" \
    --dashboard-agent-grpc-port="$(free_port)" --runtime-env-agent-port="$(free_port)" \
    --metrics-export-port="$(free_port)" --node-manager-port="$(free_port)" --object-manager-port="$(free_port)" \
    >"$STATE/start.log" 2>&1 &
  local starter=$!
  echo "$starter" >"$STATE/ray.pgid"
  if ! wait "$starter"; then
    log "ray start failed:"; tail -20 "$STATE/start.log" >&2; stop; exit 1
  fi
  local address
  address="$(cat "$STATE/tmp/ray_current_cluster")"
  log "Ray head up at $address ($CPUS CPUs, state $STATE)"
  echo "export RAY_ADDRESS=$address RAY_AUTH_TOKEN_PATH=$RAY_AUTH_TOKEN_PATH RAY_USAGE_STATS_ENABLED=0"
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
