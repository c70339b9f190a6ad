#!/usr/bin/env bash
# The local lab stack for remote clients: mrac-plant, mrac-estimator, mrac-loop,
# mrac-recorder and mrac-gateway as daemons on a private DDS domain, the gateway on TLS
# with fresh tokens and the recorder's directory (LAB_DIR/recordings) to list and serve.
#
#   deploy/lab.sh up     start, wait until the gateway is healthy, write out/lab/env
#   deploy/lab.sh down   stop everything `up` started (mrac stack down: nothing is left)
#   deploy/lab.sh status
#
# out/lab/env sets NANOMRAC_SERVER, NANOMRAC_CA, NANOMRAC_TOKEN_FILE (admin),
# NANOMRAC_OPERATOR_TOKEN_FILE, NANOMRAC_VIEWER_TOKEN_FILE, NANOMRAC_DOMAIN,
# NANOMRAC_RECORDINGS (the recordings' directory), NANOMRAC_WEB_URL (the web panel: HTTPS,
# the same certificate and tokens; docs/web.md), NANOMRAC_FOXGLOVE_URL (its Foxglove
# WebSocket) and PYTHONPATH
# (the Python client and its stubs): `. out/lab/env; build/bin/mrac lab status`.
# Environment: BUILD_DIR (build), LAB_DIR (out/lab), NANOMRAC_LAB_PORT (50051; 0: any free
# port), NANOMRAC_LAB_WEB_PORT (the web panel's, 8443; 0: any free port), NANOMRAC_DOMAIN (default: one leased from the machine's registry, held by the stack's keeper), LAB_CONFIG (deploy/configs/payload_step.yaml),
# LAB_RT_CPU (unset: none; N: the loop's RT thread alone on CPU N, the rest of the stack on the others).
# The DDS domain is closed (docs/security.md): DDS Security with the PKI in LAB_DIR/dds-pki,
# made on first use and kept (its CA keys readable by root only), each service with its own
# identity, and out/lab/env sets NANOMRAC_DDS_SECURITY to the `shell` identity (reads the
# stage's state, sends nothing: commands go through the gateway). DDS_SECURITY=0: an open
# domain, bound to loopback, with a warning that says what is open.
# One stack per LAB_DIR: `up` refuses a LAB_DIR in use; `down` stops what any `up` started.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
PYGEN="${BUILD_DIR:-$ROOT/build}/python"
LAB="${LAB_DIR:-$ROOT/out/lab}"
CONFIG="${LAB_CONFIG:-$ROOT/deploy/configs/payload_step.yaml}"
PORT="${NANOMRAC_LAB_PORT:-50051}"
WEB_PORT="${NANOMRAC_LAB_WEB_PORT:-8443}"
export NANOMRAC_DDS_PROFILES="${NANOMRAC_DDS_PROFILES:-$ROOT/deploy/dds/profiles.xml}"

log() { printf '[lab] %s\n' "$*" >&2; }
SECURE=1
case "${DDS_SECURITY:-1}" in 1) ;; 0) SECURE=0 ;;
  *) log "DDS_SECURITY='${DDS_SECURITY}' (allowed: 1 closed domain, the default; 0 open, loopback only)"; exit 2 ;; esac
# The LAB_DIR's lock, held while up or down runs: a second `up` on the same LAB_DIR waits
# for none and refuses, naming who holds it.
lock() {
  mkdir -p "$LAB"
  exec 9>"$LAB/lock"
  flock -n 9 || { log "LAB_DIR $LAB is in use: another deploy/lab.sh is starting or stopping it"; exit 1; }
}
# The processes are one stack (mrac stack: a keeper holds the domain lease, starts, reaps
# and stops the services, and checks that none is left).
up_already() { [[ -f $LAB/keeper.pid ]] && kill -0 "$(cat "$LAB/keeper.pid")" 2>/dev/null; }

down() {
  if ! up_already; then rm -f "$LAB/env" "$LAB/pids"; log "nothing to stop (no stack in $LAB)"; return 0; fi
  local n
  n=$(wc -l <"$LAB/pids")
  "$BIN/mrac" stack down --dir "$LAB" 2>"$LAB/logs/down.log" || { log "down: $(cat "$LAB/logs/down.log")"; return 1; }
  rm -f "$LAB/env"
  log "stopped $n processes"
}

up() {
  for b in mrac-plant mrac-estimator mrac-loop mrac-recorder mrac-gateway mrac; do
    [[ -x $BIN/$b ]] || { log "$BIN/$b missing: build first (deploy/nanomrac.sh main)"; exit 2; }
  done
  if up_already; then log "already up in $LAB: keeper pid $(cat "$LAB/keeper.pid") (deploy/lab.sh down first)"; exit 1; fi
  mkdir -p "$LAB/logs"
  "$ROOT/deploy/make_certs.sh" "$LAB/pki" localhost 127.0.0.1 2>/dev/null
  rm -rf "$LAB/tokens"  # fresh tokens every time
  "$ROOT/deploy/make_tokens.sh" "$LAB/tokens" admin:admin operator:operator viewer:viewer
  rm -f "$LAB/port" "$LAB/web-port"
  if ((SECURE)); then
    "$ROOT/deploy/make_dds_pki.sh" "$LAB/dds-pki" 2>/dev/null
  else
    log "WARNING: DDS_SECURITY=0: the DDS domain is OPEN: any process on this host can read every" \
      "sample, estimate, command and reply and send the services any command, past the gateway's tokens and" \
      "lease; bound to loopback (127.0.0.1) only (docs/security.md)"
  fi
  # The gateway starts last (tests/bench/gateway_bench.sh takes the last pid of LAB/pids).
  "$BIN/mrac" stack up --dir "$LAB" --services plant,estimator,loop,recorder,gateway --config "$CONFIG" --configure \
    --listen "127.0.0.1:$PORT" --tls-cert "$LAB/pki/server.pem" --tls-key "$LAB/pki/server.key" \
    --tokens "$LAB/tokens/tokens" --recordings "$LAB/recordings" ${NANOMRAC_DOMAIN:+--domain "$NANOMRAC_DOMAIN"} \
    --arg gateway:--web-listen --arg "gateway:127.0.0.1:$WEB_PORT" --arg gateway:--web-port-file --arg "gateway:$LAB/web-port" \
    --arg gateway:--foxglove \
    $( ((SECURE)) && echo "--dds-pki $LAB/dds-pki") ${LAB_RT_CPU:+--rt-cpu "$LAB_RT_CPU"} --timeout 60 9>&- 2>"$LAB/logs/up.log" ||
    { log "the stack did not come up:"; cat "$LAB/logs/up.log" >&2; exit 1; }
  trap 'down' ERR
  NANOMRAC_DOMAIN=$(sed -n 's/^domain=//p' "$LAB/stack")
  for _ in $(seq 100); do [[ -s $LAB/web-port ]] && break; sleep 0.1; done
  [[ -s $LAB/web-port ]] || { log "the gateway wrote no web panel port ($LAB/web-port)"; false; }
  # The stack's env (mrac stack wrote the domain, the DDS profiles and the shell's identity),
  # and the gateway's.
  cat >>"$LAB/env" <<ENV
export NANOMRAC_SERVER=127.0.0.1:$(cat "$LAB/port")
export NANOMRAC_CA=$LAB/pki/ca.pem
export NANOMRAC_TOKEN_FILE=$LAB/tokens/admin.token
export NANOMRAC_OPERATOR_TOKEN_FILE=$LAB/tokens/operator.token
export NANOMRAC_VIEWER_TOKEN_FILE=$LAB/tokens/viewer.token
export NANOMRAC_RECORDINGS=$LAB/recordings
export NANOMRAC_WEB_URL=https://127.0.0.1:$(cat "$LAB/web-port")/
export NANOMRAC_FOXGLOVE_URL=wss://127.0.0.1:$(cat "$LAB/web-port")/foxglove
export PYTHONPATH=$ROOT/clients/python:$PYGEN\${PYTHONPATH:+:\$PYTHONPATH}
ENV
  # shellcheck disable=SC1091
  (. "$LAB/env" && "$BIN/mrac" lab health --wait 20 >/dev/null) || {
    log "the gateway did not become healthy within 20 s:"
    tail -n 5 "$LAB/logs/gateway.log" "$LAB/logs/loop.log" >&2
    false
  }
  trap - ERR
  log "up: domain $NANOMRAC_DOMAIN$( ((SECURE)) && echo " (DDS Security, $LAB/dds-pki)" || echo " (OPEN, loopback only)"), gateway on 127.0.0.1:$(cat "$LAB/port") (TLS), logs in $LAB/logs"
  log "next: . $LAB/env && $BIN/mrac lab status"
}

case "${1:-}" in
  up) lock; up ;;
  down) lock; down ;;
  status) up_already && { . "$LAB/env"; "$BIN/mrac" lab status; } || log "down" ;;
  *) echo "usage: deploy/lab.sh up|down|status" >&2; exit 2 ;;
esac
