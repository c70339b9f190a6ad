#!/usr/bin/env bash
# mrac-loop in realtime mode (40 kHz, in-process twin, mrac-estimator running) against a
# bare timer loop with the same RT bootstrap, one after the other in one run.
# Numbers, not a test. Usage: [TRANSPORT=udp|shm] tests/bench/rt_compare.sh [seconds=60] [spin_us=0]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
SECONDS_RUN="${1:-60}"
SPIN="${2:-0}"
OUT="$(mktemp -d)"
# shellcheck source=deploy/stack_lease.sh
. "$ROOT/deploy/stack_lease.sh"
if [[ -z ${NANOMRAC_DOMAIN:-} ]]; then lease_domain NANOMRAC_DOMAIN || exit 1; fi
export NANOMRAC_DDS_PROFILES="$ROOT/deploy/dds/profiles.xml"
cat >"$OUT/rt.yaml" <<YAML
experiment: {name: payload-step, duration: $SECONDS_RUN, change_time: $((SECONDS_RUN / 2))}
loop: {clock: realtime, daq: twin, rt: {priority: 80, cpu: 1, lock_memory: true, spin_us: $SPIN}}
dds: {transport: ${TRANSPORT:-udp}}
YAML
echo "bare timer loop, $SECONDS_RUN s:"
"$BIN/bare_timer" "$SECONDS_RUN" 80 1 "$SPIN"
echo "mrac-loop realtime with the in-process twin and mrac-estimator, $SECONDS_RUN s:"
taskset -c 0 "$BIN/mrac-estimator" --config "$OUT/rt.yaml" 2>"$OUT/est.log" & est=$!  # off the RT CPU
sleep 0.5
"$BIN/mrac-loop" --config "$OUT/rt.yaml" --run --json 2>"$OUT/loop.log"
kill -TERM $est; wait $est || true
rm -rf "$OUT"
