#!/usr/bin/env bash
# The local lab stack for remote clients: mrac-plant, mrac-estimator, mrac-loop,
# mrac-recorder and mrac-gateway as daemons on a private DDS domain, the gateway on TLS
# with fresh tokens and the recorder's directory (LAB_DIR/recordings) to list and serve.
#
#   deploy/lab.sh up     start, wait until the gateway is healthy, write out/lab/env
#   deploy/lab.sh down   stop everything `up` started (by pid)
#   deploy/lab.sh status
#
# out/lab/env sets NANOMRAC_SERVER, NANOMRAC_CA, NANOMRAC_TOKEN_FILE (admin),
# NANOMRAC_OPERATOR_TOKEN_FILE, NANOMRAC_VIEWER_TOKEN_FILE, NANOMRAC_DOMAIN,
# NANOMRAC_RECORDINGS (the recordings' directory) and PYTHONPATH
# (the Python client and its stubs): `. out/lab/env; build/bin/mrac lab status`.
# Environment: BUILD_DIR (build), LAB_DIR (out/lab), NANOMRAC_LAB_PORT (50051; 0: any free
# port), NANOMRAC_DOMAIN (default: one in 150..229), LAB_CONFIG (deploy/configs/payload_step.yaml).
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
export NANOMRAC_DDS_PROFILES="${NANOMRAC_DDS_PROFILES:-$ROOT/deploy/dds/profiles.xml}"

log() { printf '[lab] %s\n' "$*" >&2; }
SECURE=1
case "${DDS_SECURITY:-1}" in 1) ;; 0) SECURE=0 ;;
  *) log "DDS_SECURITY='${DDS_SECURITY}' (allowed: 1 closed domain, the default; 0 open, loopback only)"; exit 2 ;; esac
# sec IDENTITY: the value of NANOMRAC_DDS_SECURITY for it ("" for the open domain).
sec() { ((SECURE)) && echo "$LAB/dds-pki:$1" || true; }
# The LAB_DIR's lock, held while up or down runs: a second `up` on the same LAB_DIR waits
# for none and refuses, naming who holds it.
lock() {
  mkdir -p "$LAB"
  exec 9>"$LAB/lock"
  flock -n 9 || { log "LAB_DIR $LAB is in use: another deploy/lab.sh is starting or stopping it"; exit 1; }
}
alive() {  # the pids of LAB/pids still running
  [[ -f $LAB/pids ]] || return 0
  local p
  while read -r p; do [[ -n $p ]] && kill -0 "$p" 2>/dev/null && echo "$p"; done <"$LAB/pids"
  return 0
}

down() {
  [[ -f $LAB/pids ]] || { rm -f "$LAB/env"; log "nothing to stop ($LAB/pids missing)"; return 0; }
  local pids
  mapfile -t pids <"$LAB/pids"
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for _ in $(seq 50); do
    local alive=0
    for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
    ((alive)) || break
    sleep 0.1
  done
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
  rm -f "$LAB/pids" "$LAB/env"
  log "stopped ${#pids[@]} processes"
}

up() {
  for b in mrac-plant mrac-estimator mrac-loop mrac-recorder mrac-gateway mrac; do
    [[ -x $BIN/$b ]] || { log "$BIN/$b missing: build first (deploy/nanomrac.sh main)"; exit 2; }
  done
  if [[ -n $(alive) ]]; then log "already up in $LAB: pids $(alive | tr '\n' ' ')(deploy/lab.sh down first)"; exit 1; fi
  rm -f "$LAB/pids"  # a stack that died on its own
  export NANOMRAC_DOMAIN="${NANOMRAC_DOMAIN:-$((150 + ($$ % 80)))}"
  mkdir -p "$LAB/logs"
  "$ROOT/deploy/make_certs.sh" "$LAB/pki" localhost 127.0.0.1 2>/dev/null
  rm -rf "$LAB/tokens"  # fresh tokens every time
  "$ROOT/deploy/make_tokens.sh" "$LAB/tokens" admin:admin operator:operator viewer:viewer
  rm -f "$LAB/port"
  if ((SECURE)); then
    "$ROOT/deploy/make_dds_pki.sh" "$LAB/dds-pki" 2>/dev/null
  else
    log "WARNING: DDS_SECURITY=0: the DDS domain $NANOMRAC_DOMAIN is OPEN: any process on this host can read every" \
      "sample, estimate, command and reply and send the services any command, past the gateway's tokens and" \
      "lease; bound to loopback (127.0.0.1) only (docs/security.md)"
  fi
  trap 'down' ERR
  : >"$LAB/pids"
  NANOMRAC_DDS_SECURITY=$(sec plant) setsid "$BIN/mrac-plant" >"$LAB/logs/plant.log" 2>&1 </dev/null 9>&- & echo $! >>"$LAB/pids"
  NANOMRAC_DDS_SECURITY=$(sec estimator) setsid "$BIN/mrac-estimator" >"$LAB/logs/estimator.log" 2>&1 </dev/null 9>&- & echo $! >>"$LAB/pids"
  NANOMRAC_DDS_SECURITY=$(sec loop) setsid "$BIN/mrac-loop" --config "$CONFIG" --configure >"$LAB/logs/loop.log" 2>&1 </dev/null 9>&- & echo $! >>"$LAB/pids"
  NANOMRAC_DDS_SECURITY=$(sec recorder) setsid "$BIN/mrac-recorder" --dir "$LAB/recordings" >"$LAB/logs/recorder.log" 2>&1 </dev/null 9>&- & echo $! >>"$LAB/pids"
  # The gateway starts last (tests/bench/gateway_bench.sh takes the last pid).
  NANOMRAC_DDS_SECURITY=$(sec gateway) setsid "$BIN/mrac-gateway" --listen "127.0.0.1:$PORT" --port-file "$LAB/port" --tls-cert "$LAB/pki/server.pem" \
    --tls-key "$LAB/pki/server.key" --tokens "$LAB/tokens/tokens" --recordings "$LAB/recordings" \
    >"$LAB/logs/gateway.log" 2>&1 </dev/null 9>&- &
  echo $! >>"$LAB/pids"
  for _ in $(seq 100); do [[ -f $LAB/port ]] && break; sleep 0.1; done
  [[ -f $LAB/port ]] || { log "the gateway did not start:"; tail -n 5 "$LAB/logs/gateway.log" >&2; false; }
  cat >"$LAB/env" <<ENV
export NANOMRAC_SERVER=127.0.0.1:$(cat "$LAB/port")
export NANOMRAC_CA=$LAB/pki/ca.pem
export NANOMRAC_TOKEN_FILE=$LAB/tokens/admin.token
export NANOMRAC_OPERATOR_TOKEN_FILE=$LAB/tokens/operator.token
export NANOMRAC_VIEWER_TOKEN_FILE=$LAB/tokens/viewer.token
export NANOMRAC_DOMAIN=$NANOMRAC_DOMAIN
export NANOMRAC_RECORDINGS=$LAB/recordings
export NANOMRAC_DDS_SECURITY=$(sec shell)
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
  status) [[ -f $LAB/pids ]] && { . "$LAB/env"; "$BIN/mrac" lab status; } || log "down" ;;
  *) echo "usage: deploy/lab.sh up|down|status" >&2; exit 2 ;;
esac
