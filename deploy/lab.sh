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
# port), NANOMRAC_DOMAIN (default: one in 150..229), LAB_CONFIG (deploy/configs/payload_step.yaml),
# DDS_SECURITY=1: a closed DDS domain (docs/security.md): the PKI in LAB_DIR/dds-pki, each
# service with its own identity, and out/lab/env sets NANOMRAC_DDS_SECURITY to the
# launcher's identity for `mrac ctl`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
PYGEN="${BUILD_DIR:-$ROOT/build}/python"
LAB="${LAB_DIR:-$ROOT/out/lab}"
CONFIG="${LAB_CONFIG:-$ROOT/deploy/configs/payload_step.yaml}"
PORT="${NANOMRAC_LAB_PORT:-50051}"
export NANOMRAC_DDS_PROFILES="${NANOMRAC_DDS_PROFILES:-$ROOT/deploy/dds/profiles.xml}"

log() { printf '[lab] %s\n' "$*" >&2; }
# sec IDENTITY: the value of NANOMRAC_DDS_SECURITY for it ("" when DDS_SECURITY is not 1: off).
sec() { [[ ${DDS_SECURITY:-0} == 1 ]] && echo "$LAB/dds-pki:$1" || true; }

down() {
  [[ -f $LAB/pids ]] || { log "nothing to stop ($LAB/pids missing)"; return 0; }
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
  rm -f "$LAB/pids"
  log "stopped ${#pids[@]} processes"
}

up() {
  for b in mrac-plant mrac-estimator mrac-loop mrac-recorder mrac-gateway mrac; do
    [[ -x $BIN/$b ]] || { log "$BIN/$b missing: build first (deploy/nanomrac.sh main)"; exit 2; }
  done
  if [[ -f $LAB/pids ]]; then log "already up (deploy/lab.sh down first)"; exit 1; fi
  export NANOMRAC_DOMAIN="${NANOMRAC_DOMAIN:-$((150 + ($$ % 80)))}"
  mkdir -p "$LAB/logs"
  "$ROOT/deploy/make_certs.sh" "$LAB/pki" localhost 127.0.0.1 2>/dev/null
  rm -rf "$LAB/tokens"  # fresh tokens every time
  "$ROOT/deploy/make_tokens.sh" "$LAB/tokens" admin:admin operator:operator viewer:viewer
  rm -f "$LAB/port"
  if [[ ${DDS_SECURITY:-0} == 1 ]]; then "$ROOT/deploy/make_dds_pki.sh" "$LAB/dds-pki" 2>/dev/null; fi
  trap 'down' ERR
  : >"$LAB/pids"
  NANOMRAC_DDS_SECURITY=$(sec plant) setsid "$BIN/mrac-plant" >"$LAB/logs/plant.log" 2>&1 </dev/null & echo $! >>"$LAB/pids"
  NANOMRAC_DDS_SECURITY=$(sec estimator) setsid "$BIN/mrac-estimator" >"$LAB/logs/estimator.log" 2>&1 </dev/null & echo $! >>"$LAB/pids"
  NANOMRAC_DDS_SECURITY=$(sec loop) setsid "$BIN/mrac-loop" --config "$CONFIG" --configure >"$LAB/logs/loop.log" 2>&1 </dev/null & echo $! >>"$LAB/pids"
  NANOMRAC_DDS_SECURITY=$(sec recorder) setsid "$BIN/mrac-recorder" --dir "$LAB/recordings" >"$LAB/logs/recorder.log" 2>&1 </dev/null & echo $! >>"$LAB/pids"
  # The gateway starts last (tests/bench/gateway_bench.sh takes the last pid).
  NANOMRAC_DDS_SECURITY=$(sec gateway) setsid "$BIN/mrac-gateway" --listen "127.0.0.1:$PORT" --port-file "$LAB/port" --tls-cert "$LAB/pki/server.pem" \
    --tls-key "$LAB/pki/server.key" --tokens "$LAB/tokens/tokens" --recordings "$LAB/recordings" \
    >"$LAB/logs/gateway.log" 2>&1 </dev/null &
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
export NANOMRAC_DDS_SECURITY=$(sec launcher)
export PYTHONPATH=$ROOT/clients/python:$PYGEN\${PYTHONPATH:+:\$PYTHONPATH}
ENV
  # shellcheck disable=SC1091
  (. "$LAB/env" && "$BIN/mrac" lab health --wait 20 >/dev/null) || {
    log "the gateway did not become healthy within 20 s:"
    tail -n 5 "$LAB/logs/gateway.log" "$LAB/logs/loop.log" >&2
    false
  }
  trap - ERR
  log "up: domain $NANOMRAC_DOMAIN$([[ ${DDS_SECURITY:-0} == 1 ]] && echo " (DDS Security, $LAB/dds-pki)"), gateway on 127.0.0.1:$(cat "$LAB/port") (TLS), logs in $LAB/logs"
  log "next: . $LAB/env && $BIN/mrac lab status"
}

case "${1:-}" in
  up) up ;;
  down) down ;;
  status) [[ -f $LAB/pids ]] && { . "$LAB/env"; "$BIN/mrac" lab status; } || log "down" ;;
  *) echo "usage: deploy/lab.sh up|down|status" >&2; exit 2 ;;
esac
