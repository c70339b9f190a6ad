#!/usr/bin/env bash
# Deploy.Compose: the stack of deploy/docker-compose.yml for real, through the one launcher
# (deploy/compose.sh up: mrac stack up --compose; its status, kill and down). Needs docker.io,
# docker-compose and debootstrap (the README's test command installs them); starts a dockerd
# (bridge and pools in 198.18.0.0/15, no iptables rules) if none runs, builds the runtime image on the local
# debootstrap base, brings the six services up healthy on a subnet of its own, and runs
# tests/deploy/compose_client.py on the host against the gateway's 127.0.0.1 port:
# a shortened payload-change run equal to `mrac sim --config`, its recording in the
# volume, the estimator container killed mid-run and restarted while the loop runs on.
# DDS Security is on in the stack: from the host, a participant without its certificates
# sees no loop, one with the PKI's test identity does. Then the variant with a discovery
# server (docker-compose.discovery-server.yml) comes up and runs a short lockstep run equal
# to `mrac sim`.
# Tears everything down: containers, network, volumes, the image it built, the dockerd it
# started (by pid) and its bridge. The local base image stays cached for the next run
# (deploy/docker/make_base_image.sh; docker rmi nanomrac/bookworm-runtime:... removes it).
# Skips (77) only when no dockerd can run here, saying why.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${NANOMRAC_BIN_DIR:-$ROOT/build/bin}"
log() { printf '[compose-test] %s\n' "$*" >&2; }
[[ $(id -u) -eq 0 ]] || { log "SKIP: needs root (dockerd, volumes)"; exit 77; }

missing=()
for p in docker.io docker-compose debootstrap; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# Installing is the README commands' job (deploy/nanomrac.sh test installs these), never a test's.
((${#missing[@]} == 0)) || { log "SKIP: not installed: ${missing[*]} (deploy/nanomrac.sh test installs them)"; exit 77; }

T0=$SECONDS
export NANOMRAC_COMPOSE_DIR
NANOMRAC_COMPOSE_DIR=$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-compose.XXXXXX")
export COMPOSE_PROJECT_NAME="nmtest$$"
export NANOMRAC_SUBNET="198.19.201.0/24"
export BUILD_DIR
BUILD_DIR="$(dirname "$BIN")"
export NANOMRAC_BIN_DIR="$BIN"
NANOMRAC_GATEWAY_PORT=$(/usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
export NANOMRAC_GATEWAY_PORT
[[ -x /usr/bin/docker ]] && export DOCKER=/usr/bin/docker || export DOCKER=docker
C="$ROOT/deploy/compose.sh"
image_before=""

cleanup() {
  local rc=$?
  trap - EXIT INT TERM
  NANOMRAC_KEEP_DOCKERD=1 "$C" down --volumes >/dev/null 2>&1 || true
  if "$DOCKER" info >/dev/null 2>&1; then
    # What `down` could not remove: say so, then remove it.
    left=$("$DOCKER" ps -aq --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME")
    [[ -n $left ]] && { log "removing leftover containers"; "$DOCKER" rm -f $left >/dev/null 2>&1; }
    for v in $("$DOCKER" volume ls -q --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME"); do
      log "removing leftover volume $v"; "$DOCKER" volume rm -f "$v" >/dev/null 2>&1
    done
    for n in $("$DOCKER" network ls -q --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME"); do
      log "removing leftover network $n"; "$DOCKER" network rm "$n" >/dev/null 2>&1
    done
    [[ -n ${IMAGE:-} && -z $image_before ]] && "$DOCKER" rmi "$IMAGE" >/dev/null 2>&1
  fi
  "$C" stop-dockerd >/dev/null 2>&1 || true  # the dockerd it started (by pid) and its bridge
  rm -rf "$NANOMRAC_COMPOSE_DIR"
  log "cleaned up (total $((SECONDS - T0)) s)"
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 1' INT TERM

"$C" dockerd
case $? in
  0) ;;
  3) log "SKIP: no dockerd can run here (see above)"; trap - EXIT; rm -rf "$NANOMRAC_COMPOSE_DIR"; exit 77 ;;
  *) log "FAIL: deploy/compose.sh dockerd"; exit 1 ;;
esac
# The image this test builds is removed at the end unless it was there before.
t=$SECONDS
before=$("$DOCKER" images --format '{{.Repository}}:{{.Tag}}' nanomrac/runtime)
IMAGE=$("$C" image) || { log "FAIL: the runtime image"; exit 1; }
grep -qx "$IMAGE" <<<"$before" && image_before=1
log "image $IMAGE in $((SECONDS - t)) s, $("$DOCKER" image inspect -f '{{.Size}}' "$IMAGE" | awk '{printf "%.0f MB", $1 / 1e6}')"
"$C" up || { log "FAIL: the stack did not come up"; exit 1; }
log "stack healthy $(cat "$NANOMRAC_COMPOSE_DIR/up_seconds") s after docker-compose up"
# DDS Security is on: from this host (multicast reaches the stack's bridge), a participant
# without the deployment's certificates sees no loop; with the PKI's test identity it does.
unset NANOMRAC_DISCOVERY_SERVERS NANOMRAC_DDS_SECURITY
# (NANOMRAC_DDS_OPEN=network: an unsecured participant is loopback-only otherwise, and would
# see nothing on the stack's bridge whatever the stack's security.)
out=$(NANOMRAC_DOMAIN=0 NANOMRAC_DDS_OPEN=network "$BIN/mrac" ctl --issuer compose-test --timeout 4 status 2>&1) &&
  { log "FAIL: a participant without a certificate saw the loop: $out"; exit 1; }
log "without a certificate: $out"
# (NANOMRAC_DDS_LOG=warning: each discovery and authentication event is in ctl.err, said if
# it fails; a wait beside a stuck handshake is tried once more by mrac ctl itself.)
out=$(NANOMRAC_DOMAIN=0 NANOMRAC_DDS_SECURITY="$NANOMRAC_COMPOSE_DIR/dds-pki:test" NANOMRAC_DDS_LOG=warning \
  "$BIN/mrac" ctl --issuer compose-test --timeout 20 status 2>"$NANOMRAC_COMPOSE_DIR/ctl.err") ||
  { log "FAIL: the PKI's test identity does not see the loop: $(tail -n 30 "$NANOMRAC_COMPOSE_DIR/ctl.err")"; exit 1; }
# (stdout is the status's JSON alone: Fast DDS's own messages go to stderr.)
state=$(/usr/bin/python3 -c 'import json,sys; print(json.loads(sys.argv[1])["state"])' "$out") ||
  { log "FAIL: mrac ctl status printed no status JSON: '$out'"; exit 1; }
log "with the deployment's test identity: the loop is $state"
# shellcheck disable=SC1091
. "$NANOMRAC_COMPOSE_DIR/env"
export NANOMRAC_LOOP_RT_RUNTIME_US
NANOMRAC_LOOP_RT_RUNTIME_US=$(cat "$NANOMRAC_COMPOSE_DIR/dockerd.rt" 2>/dev/null || echo 0)
/usr/bin/python3 "$ROOT/tests/deploy/compose_client.py" || {
  log "FAIL: the client's checks (above); the containers and the end of their logs:"
  "$DOCKER" ps -a --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME" --format '{{.Names}} {{.Status}}' >&2
  NANOMRAC_IMAGE=$IMAGE docker-compose -f "$ROOT/deploy/docker-compose.yml" logs --no-color --tail 12 >&2 2>&1
  exit 1
}

# The other variant: discovery through the stack's Fast DDS discovery server (no multicast
# needed; without DDS Security, docker-compose.discovery-server.yml says why): up healthy,
# a short lockstep run through the gateway equal to `mrac sim --config`.
NANOMRAC_KEEP_DOCKERD=1 "$C" down --volumes >/dev/null 2>&1 || { log "FAIL: down"; exit 1; }
# mrac stack down's own check: nothing of the project left (containers, volumes).
grep -qx 'left=' "$NANOMRAC_COMPOSE_DIR/stack/down" ||
  { log "FAIL: mrac stack down left: $(cat "$NANOMRAC_COMPOSE_DIR/stack/down" 2>&1)"; exit 1; }
n=$("$DOCKER" ps -aq --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME" | wc -l)
((n == 0)) || { log "FAIL: $n containers of the project after mrac stack down said none"; exit 1; }
"$BIN/mrac" stack status --dir "$NANOMRAC_COMPOSE_DIR/stack" >/dev/null 2>&1 &&
  { log "FAIL: mrac stack status says the stack runs after down"; exit 1; }
log "down: $(tr '\n' ' ' <"$NANOMRAC_COMPOSE_DIR/stack/down")"
# Up again, with a gateway that stays unhealthy in its container's first start (as one whose
# secured pair with the loop never started talking): `mrac stack up` restarts it once half its
# timeout has passed, and the stack comes up.
NANOMRAC_COMPOSE_DISCOVERY=server NANOMRAC_COMPOSE_OVERRIDE="$ROOT/tests/deploy/gateway_unhealthy_once.yml" \
  NANOMRAC_COMPOSE_UP_TIMEOUT=60 "$C" up 2>"$NANOMRAC_COMPOSE_DIR/ds-up.log" ||
  { cat "$NANOMRAC_COMPOSE_DIR/ds-up.log" >&2; log "FAIL: the stack with the discovery server did not come up"; exit 1; }
grep -q "not up within 30 s: restarting gateway (1 of 2)" "$NANOMRAC_COMPOSE_DIR/ds-up.log" ||
  { cat "$NANOMRAC_COMPOSE_DIR/ds-up.log" >&2; log "FAIL: mrac stack up did not restart the unhealthy gateway (its output above)"; exit 1; }
grep -q "restarting gateway (2 of 2)" "$NANOMRAC_COMPOSE_DIR/ds-up.log" &&
  { cat "$NANOMRAC_COMPOSE_DIR/ds-up.log" >&2; log "FAIL: the gateway was restarted twice (healthy after its first restart)"; exit 1; }
log "with the discovery server: the gateway unhealthy at first, restarted by mrac stack up; 6 services healthy $(cat "$NANOMRAC_COMPOSE_DIR/up_seconds") s after docker-compose up"
cat >"$NANOMRAC_COMPOSE_DIR/ds.yaml" <<YAML
experiment: {name: payload-step, duration: 1, change_time: 0.5}
loop: {clock: lockstep, daq: dds, daq_timeout_ms: 10000}
YAML
# shellcheck disable=SC1091
. "$NANOMRAC_COMPOSE_DIR/env"
ds_run() {
  local lease
  lease=$("$BIN/mrac" lab --json lease acquire --ttl 300 | /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["lease_id"])') &&
    "$BIN/mrac" lab config apply "$NANOMRAC_COMPOSE_DIR/ds.yaml" >/dev/null &&
    "$BIN/mrac" lab --json run start --config "$NANOMRAC_COMPOSE_DIR/ds.yaml" --wait >"$NANOMRAC_COMPOSE_DIR/ds-run.json" &&
    "$BIN/mrac" lab lease release "$lease" >/dev/null
}
ds_run 2>"$NANOMRAC_COMPOSE_DIR/ds-run.log" ||
  { log "FAIL: the run through the discovery-server stack: $(tail -n 2 "$NANOMRAC_COMPOSE_DIR/ds-run.log")"; exit 1; }
"$BIN/mrac" sim --config "$NANOMRAC_COMPOSE_DIR/ds.yaml" --json --no-progress >"$NANOMRAC_COMPOSE_DIR/ds-sim.json" || { log "FAIL: mrac sim"; exit 1; }
/usr/bin/python3 - "$NANOMRAC_COMPOSE_DIR/ds-run.json" "$NANOMRAC_COMPOSE_DIR/ds-sim.json" <<'PY' || { log "FAIL: the discovery-server stack's run differs from mrac sim"; exit 1; }
import json, sys
run, sim = (json.load(open(p)) for p in sys.argv[1:3])
s, t = run["summary"], sim["tracking"]
assert s["rmse_um"] == t["rmse_um"] and s["max_err_um"] == t["max_err_um"], (s, t)
print("[compose-test] with the discovery server: 1 s lockstep run, RMSE %.17g um = mrac sim" % s["rmse_um"])
PY
log "PASS"
