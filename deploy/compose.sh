#!/usr/bin/env bash
# The nanomrac stack in Docker (deploy/docker-compose.yml): image, certificates, tokens,
# and a dockerd with addresses in 198.18.0.0/15 if none runs.
#
#   deploy/compose.sh up      build the image if needed, start the stack, wait until every
#                             service is healthy, write NANOMRAC_COMPOSE_DIR/env (for mrac lab)
#   deploy/compose.sh demo    up, the payload-change experiment through the gateway with
#                             `mrac lab` on this host next to `mrac sim --config`, the run's
#                             recording from the volume, down
#   deploy/compose.sh down    stop and remove the stack (and the dockerd `up` started, unless
#                             NANOMRAC_KEEP_DOCKERD=1); --volumes also removes the recordings' and the run book's volumes
#   deploy/compose.sh status  the services' state and health (mrac stack status, JSON)
#   deploy/compose.sh image   build the runtime image only; prints its name
#
# Environment: BUILD_DIR (build), NANOMRAC_COMPOSE_DIR (out/compose: pki, tokens, dds-pki
# (DDS Security, on in this deployment), dds (each container's part of it), env),
# COMPOSE_PROJECT_NAME (nanomrac), NANOMRAC_GATEWAY_PORT (50051), NANOMRAC_SUBNET
# (198.19.200.0/24), NANOMRAC_COMPOSE_DISCOVERY (multicast: DDS Security on, the default;
# server: a discovery server at NANOMRAC_DISCOVERY_IP, .10 of the subnet, and no DDS
# Security — Fast DDS 2.9 cannot authenticate through one), NANOMRAC_DEMO_CONFIG
# (deploy/configs/payload_step.yaml), NANOMRAC_COMPOSE_OVERRIDE (below),
# NANOMRAC_COMPOSE_UP_TIMEOUT (180 s for every container to be healthy; after half of it, a
# service running unhealthy is restarted), DOCKER (Debian's /usr/bin/docker if present).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${BUILD_DIR:-$ROOT/build}"
BIN="$BUILD/bin"
STATE="${NANOMRAC_COMPOSE_DIR:-$ROOT/out/compose}"
export COMPOSE_PROJECT_NAME="${COMPOSE_PROJECT_NAME:-nanomrac}"
export NANOMRAC_GATEWAY_PORT="${NANOMRAC_GATEWAY_PORT:-50051}"
export NANOMRAC_SUBNET="${NANOMRAC_SUBNET:-198.19.200.0/24}"
export NANOMRAC_DISCOVERY_IP="${NANOMRAC_DISCOVERY_IP:-${NANOMRAC_SUBNET%.*}.10}"
export NANOMRAC_SECRETS="$STATE"
if [[ -z ${DOCKER:-} ]]; then
  if [[ -x /usr/bin/docker ]]; then DOCKER=/usr/bin/docker; else DOCKER=docker; fi
fi
export DOCKER
FILES=(--compose "$ROOT/deploy/docker-compose.yml")  # mrac stack up's
COMPOSE=(docker-compose -f "$ROOT/deploy/docker-compose.yml")     # (its logs, when something failed)
# NANOMRAC_COMPOSE_DISCOVERY=server: discovery through a Fast DDS discovery server
# (docker-compose.discovery-server.yml), without DDS Security; default multicast, secured.
# `up` keeps the choice in STATE/discovery for status and down.
DISCOVERY="${NANOMRAC_COMPOSE_DISCOVERY:-$(cat "$STATE/discovery" 2>/dev/null || echo multicast)}"
case "$DISCOVERY" in
  multicast) SERVICES=5 ;;
  server)
    COMPOSE+=(-f "$ROOT/deploy/docker-compose.discovery-server.yml")
    FILES+=(--compose "$ROOT/deploy/docker-compose.discovery-server.yml")
    SERVICES=6 ;;
  *) echo "compose.sh: NANOMRAC_COMPOSE_DISCOVERY '$DISCOVERY' (allowed: multicast, server)" >&2; exit 2 ;;
esac
# NANOMRAC_COMPOSE_OVERRIDE: one more compose file for up, after the others (a site's own
# settings; the compose test's tests/deploy/gateway_unhealthy_once.yml).
if [[ -n ${NANOMRAC_COMPOSE_OVERRIDE:-} ]]; then
  [[ -f $NANOMRAC_COMPOSE_OVERRIDE ]] || { echo "compose.sh: NANOMRAC_COMPOSE_OVERRIDE '$NANOMRAC_COMPOSE_OVERRIDE': no such file" >&2; exit 2; }
  COMPOSE+=(-f "$NANOMRAC_COMPOSE_OVERRIDE")
  FILES+=(--compose "$NANOMRAC_COMPOSE_OVERRIDE")
fi
# dockerd, when this script starts one: its bridge and address pools in the benchmark
# range (never docker's private-range defaults), no iptables rules of its own (the stack
# needs no NAT: it talks to nothing outside, and the gateway is published by docker-proxy),
# and an RT budget for the loop's cgroup (RT group scheduling).
DOCKERD_ARGS=(--bip 198.19.0.1/24 --default-address-pool "base=198.19.64.0/18,size=24"
  --iptables=false --ip-masq=false --cpu-rt-runtime 900000)
LOOP_RT_RUNTIME_US=850000

log() { printf '[compose] %s\n' "$*" >&2; }
die() { log "error: $*"; exit 1; }

need() {
  for b in "$@"; do command -v "$b" >/dev/null || die "$b is missing (deploy/nanomrac.sh compose installs docker.io, docker-compose, debootstrap)"; done
}

ensure_dockerd() {
  mkdir -p "$STATE"
  if "$DOCKER" info >/dev/null 2>&1; then
    [[ -f $STATE/dockerd.pid ]] || log "using the running dockerd"
    return 0
  fi
  [[ $(id -u) -eq 0 ]] || { log "no dockerd runs and starting one needs root"; return 1; }
  command -v dockerd >/dev/null || { log "no dockerd runs and none is installed (apt-get install docker.io)"; return 1; }
  local had_bridge=0
  ip link show docker0 >/dev/null 2>&1 && had_bridge=1
  log "starting dockerd (bridge 198.19.0.1/24, pools 198.19.64.0/18, no iptables, RT budget 0.9 s/s); log $STATE/dockerd.log"
  setsid dockerd "${DOCKERD_ARGS[@]}" --pidfile "$STATE/dockerd.pid" >"$STATE/dockerd.log" 2>&1 </dev/null &
  echo "$had_bridge" >"$STATE/dockerd.had_bridge"
  for _ in $(seq 150); do
    "$DOCKER" info >/dev/null 2>&1 && { echo "$LOOP_RT_RUNTIME_US" >"$STATE/dockerd.rt"; return 0; }
    kill -0 "$(cat "$STATE/dockerd.pid" 2>/dev/null || echo 0)" 2>/dev/null || [[ ! -f $STATE/dockerd.pid ]] || break
    sleep 0.2
  done
  log "dockerd did not start; the end of its log:"
  tail -n 8 "$STATE/dockerd.log" >&2
  stop_dockerd
  return 1
}

stop_dockerd() {
  [[ -f $STATE/dockerd.pid ]] || return 0
  local pid
  pid=$(cat "$STATE/dockerd.pid")
  kill -TERM "$pid" 2>/dev/null || true
  for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  kill -KILL "$pid" 2>/dev/null || true
  [[ $(cat "$STATE/dockerd.had_bridge" 2>/dev/null || echo 1) == 0 ]] && ip link del docker0 2>/dev/null || true
  rm -f "$STATE/dockerd.pid" "$STATE/dockerd.had_bridge" "$STATE/dockerd.rt"
  log "stopped the dockerd this script started"
}

# The runtime image: the local base (debootstrap) + stage.sh's files; tagged by content.
image() {
  for b in mrac mrac-loop mrac-estimator mrac-plant mrac-recorder mrac-gateway; do
    [[ -x $BIN/$b ]] || die "$BIN/$b missing: build first (deploy/nanomrac.sh build)"
  done
  local base stage tag
  base=$(DOCKER="$DOCKER" "$ROOT/deploy/docker/make_base_image.sh")
  stage="$STATE/stage"
  "$ROOT/deploy/docker/stage.sh" "$BUILD" "$stage"
  tag=$( (echo "$base"; cd "$stage" && find . -type f -print0 | sort -z | xargs -0 sha256sum) | sha256sum | cut -c1-12)
  local img="nanomrac/runtime:$tag"
  if ! "$DOCKER" image inspect "$img" >/dev/null 2>&1; then
    log "building $img on $base"
    "$DOCKER" build -q --build-arg "BASE=$base" -t "$img" "$stage" >/dev/null 2>"$STATE/build.log" ||
      { tail -n 20 "$STATE/build.log" >&2; die "docker build failed"; }
    # Older builds' images are not needed any more (one in use by a container stays).
    local old
    for old in $("$DOCKER" images --format '{{.Repository}}:{{.Tag}}' nanomrac/runtime); do
      [[ $old == "$img" ]] || "$DOCKER" rmi "$old" >/dev/null 2>&1 || true
    done
  fi
  rm -rf "$stage"
  echo "$img"
}

# The services that are DDS participants, each with its own identity of the DDS PKI.
DDS_IDENTITIES=(plant estimator loop recorder gateway)

secrets() {
  "$ROOT/deploy/make_certs.sh" "$STATE/pki" localhost 127.0.0.1 2>/dev/null
  rm -rf "$STATE/tokens"  # fresh tokens for every stack
  "$ROOT/deploy/make_tokens.sh" "$STATE/tokens" admin:admin operator:operator viewer:viewer
  # DDS Security (docs/security.md): the deployment's PKI stays on this host (the CA keys in
  # dds-pki/private); each container mounts dds/<service>: the three public files and its
  # own identity, nothing else.
  "$ROOT/deploy/make_dds_pki.sh" "$STATE/dds-pki" --domain 0 2>/dev/null
  rm -rf "$STATE/dds"
  local s
  for s in "${DDS_IDENTITIES[@]}"; do
    mkdir -p "$STATE/dds/$s"
    cp "$STATE/dds-pki"/{identity_ca.pem,permissions_ca.pem,governance.p7s} "$STATE/dds/$s/"
    cp -a "$STATE/dds-pki/$s" "$STATE/dds/$s/"
  done
}

write_env() {
  cat >"$STATE/env" <<ENV
export NANOMRAC_SERVER=127.0.0.1:$NANOMRAC_GATEWAY_PORT
export NANOMRAC_CA=$STATE/pki/ca.pem
export NANOMRAC_TOKEN_FILE=$STATE/tokens/admin.token
export NANOMRAC_OPERATOR_TOKEN_FILE=$STATE/tokens/operator.token
export NANOMRAC_VIEWER_TOKEN_FILE=$STATE/tokens/viewer.token
export COMPOSE_PROJECT_NAME=$COMPOSE_PROJECT_NAME
export PYTHONPATH=$ROOT/clients/python:$BUILD/python\${PYTHONPATH:+:\$PYTHONPATH}
ENV
}

up() {
  need docker-compose debootstrap
  ensure_dockerd
  local t0=$SECONDS
  NANOMRAC_IMAGE=$(image)
  export NANOMRAC_IMAGE
  echo "$NANOMRAC_IMAGE" >"$STATE/image"
  local t_image=$((SECONDS - t0))
  # The loop's RT budget only where this script's dockerd grants one to containers.
  export NANOMRAC_LOOP_RT_RUNTIME_US="${NANOMRAC_LOOP_RT_RUNTIME_US:-$(cat "$STATE/dockerd.rt" 2>/dev/null || echo 0)}"
  secrets
  echo "$DISCOVERY" >"$STATE/discovery"
  log "image $NANOMRAC_IMAGE ($t_image s); project $COMPOSE_PROJECT_NAME, subnet $NANOMRAC_SUBNET, gateway on 127.0.0.1:$NANOMRAC_GATEWAY_PORT"
  if [[ $DISCOVERY == server ]]; then
    log "DDS: discovery through the discovery server at $NANOMRAC_DISCOVERY_IP, without DDS Security (Fast DDS 2.9 cannot authenticate through one)"
  else
    log "DDS: closed domain (DDS Security, PKI in $STATE/dds-pki), multicast discovery on the stack's network"
  fi
  # The one launcher (mrac stack, stack/compose.hpp): docker-compose up -d (which itself
  # waits for the health checks depends_on names: plant, loop; discovery), then until every
  # container is healthy by its own health check; not in 180 s: what it saw, and down again.
  local t_up=$SECONDS
  "$BIN/mrac" stack up --dir "$STATE/stack" "${FILES[@]}" --project "$COMPOSE_PROJECT_NAME" --timeout "${NANOMRAC_COMPOSE_UP_TIMEOUT:-180}" ||
    die "the stack did not become healthy (above; docker-compose's output in $STATE/stack/logs/up.log)"
  write_env
  # Ready for a run: the gateway sees the estimator's and the plant's status (discovery and,
  # secured, the handshakes have reached every pair that matters). Not seen after 40 s: the
  # missing ones are restarted once (a new participant, new handshakes) — seen once, under
  # two busy loops, a secured stack whose gateway never saw them (Fast DDS 2.9); after 90 s
  # it is an error that shows what the gateway sees and the services' logs.
  local missing="" t_ready=$SECONDS restarted=0
  while :; do
    missing=$( (. "$STATE/env" && "$BIN/mrac" lab --json status 2>/dev/null) | /usr/bin/python3 -c '
import json, sys
try:
    n = {x["node"]: x.get("age_s", 1e9) for x in json.load(sys.stdin).get("nodes", [])}
except ValueError:
    n = {}
print(" ".join(k[5:] for k in ("mrac-estimator", "mrac-plant") if n.get(k, 1e9) >= 2))' 2>/dev/null || echo "estimator plant")
    [[ -z $missing ]] && break
    if ((SECONDS - t_ready > 40 && !restarted)); then
      log "the gateway does not see: $missing after 40 s; restarting it (them) once"
      # (a TERM to its process: it ends, and Docker's restart policy starts it again)
      for m in $missing; do "$BIN/mrac" stack kill "$m" --dir "$STATE/stack" >/dev/null || true; done
      restarted=1
    fi
    if ((SECONDS - t_ready > 90)); then
      log "what the gateway sees:"
      (. "$STATE/env" && "$BIN/mrac" lab status) >&2 || true
      "${COMPOSE[@]}" logs --no-color --tail 15 >&2 2>&1 || true
      die "the gateway never saw: $missing"
    fi
    sleep 0.5
  done
  echo $((SECONDS - t_up)) >"$STATE/up_seconds"
  log "up: $SERVICES services healthy and the stage ready $((SECONDS - t_up)) s after docker-compose up; . $STATE/env && $BIN/mrac lab status"
}

down() {
  mkdir -p "$STATE"
  local vol=()
  [[ ${1:-} == --volumes ]] && vol=(--volumes)
  if [[ -f $STATE/stack/stack ]] && "$DOCKER" info >/dev/null 2>&1; then
    "$BIN/mrac" stack down --dir "$STATE/stack" "${vol[@]}" 2>"$STATE/down.log" || { cat "$STATE/down.log" >&2; }
  fi
  ((${NANOMRAC_KEEP_DOCKERD:-0})) || stop_dockerd
  rm -f "$STATE/env" "$STATE/discovery"
  log "down${vol:+ (volumes removed)}"
}

status() { "$BIN/mrac" stack status --dir "$STATE/stack"; }

demo() {
  local cfg="${NANOMRAC_DEMO_CONFIG:-$ROOT/deploy/configs/payload_step.yaml}"
  up
  local rc=0
  (
    set -e
    # shellcheck disable=SC1091
    . "$STATE/env"
    m="$BIN/mrac"
    lease=$("$m" lab --json lease acquire --ttl 600 | /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["lease_id"])')
    trap '"$m" lab lease release "$lease" >/dev/null 2>&1 || true' EXIT
    "$m" lab config apply "$cfg" >/dev/null
    log "the payload-change experiment through the gateway ($(basename "$cfg"), lockstep): mrac lab run start --wait"
    "$m" lab --json run start --config "$cfg" --wait >"$STATE/run.json"
    "$m" lab run show runs/current
    "$m" sim --config "$cfg" --json --no-progress >"$STATE/sim.json"
    /usr/bin/python3 - "$STATE/run.json" "$STATE/sim.json" <<'PY'
import json, sys
run, sim = (json.load(open(p)) for p in sys.argv[1:3])
s, t, f = run["summary"], sim["tracking"], sim["estimates"]["final"]
print("through the stack: RMSE (last second) %.6g um, max %.6g um, final b0 %.8g a1 %.8g a0 %.8g"
      % (s["rmse_um"], s["max_err_um"], s["final_estimate"]["b0"], s["final_estimate"]["a1"], s["final_estimate"]["a0"]))
print("mrac sim --config:  RMSE (last second) %.6g um, max %.6g um, final b0 %.8g a1 %.8g a0 %.8g"
      % (t["rmse_um"], t["max_err_um"], f["b0"], f["a1"], f["a0"]))
same = s["rmse_um"] == t["rmse_um"] and s["final_estimate"]["b0"] == f["b0"] and s["final_estimate"]["a0"] == f["a0"]
print("identical (bit for bit)" if same else "DIFFERENT")
sys.exit(0 if same else 1)
PY
    sleep 2
    "$m" lab record list
  ) || rc=$?
  down --volumes
  return "$rc"
}

case "${1:-}" in
  up) up ;;
  down) shift; down "$@" ;;
  status) status ;;
  demo) demo ;;
  image) need debootstrap; ensure_dockerd; image ;;
  dockerd) ensure_dockerd || exit 3 ;;  # (tests) a dockerd, or exit 3 when none can start
  stop-dockerd) stop_dockerd ;;         # (tests) the dockerd this script started, if any
  *) echo "usage: deploy/compose.sh up|demo|down [--volumes]|status|image|dockerd" >&2; exit 2 ;;
esac
