#!/usr/bin/env bash
# The lockstep DAQ against its floor (issue 21; docs/benchmarks.md, "The DAQ's floor"): for
# each transport the project can use on one host (dds.transport udp: UDPv4 on loopback; shm:
# Fast DDS's defaults, shared memory) and open / secured (a fresh PKI of make_dds_pki.sh), in
# one run:
#   1. the floor: bench_daq_floor's ping-pong of the DAQ's own messages on the DAQ's topics
#      (round trips per second, p50 / p99 / max);
#   2. a lockstep run of stationary-1 through mrac-plant, mrac-estimator and mrac-loop on the
#      same transport (a stack of `mrac stack`), its samples per second of wall time (the
#      time of `mrac ctl run`: configure, start, run, summary) and its real-time factor;
#   3. the ratio of the two: what of the transport's floor the lockstep loop reaches.
# Numbers, not a test. Usage: tests/bench/daq_floor.sh [round trips=20000] [run seconds=2]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
N="${1:-20000}"
RUN_S="${2:-2}"
export NANOMRAC_DDS_PROFILES="$ROOT/deploy/dds/profiles.xml"
# shellcheck source=deploy/stack_lease.sh
. "$ROOT/deploy/stack_lease.sh"
lease_domain D || exit 1
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-daqfloor.XXXXXX")"
pong=""
cleanup() {
  stacks_down "$W"
  [[ -n $pong ]] && kill -TERM "$pong" 2>/dev/null && wait "$pong" 2>/dev/null
  rm -rf "$W"
}
trap cleanup EXIT
"$ROOT/deploy/make_dds_pki.sh" "$W/pki" >/dev/null 2>&1
printf '%-9s %-8s %12s %9s %9s %9s   %14s %6s   %s\n' transport domain "floor RT/s" "p50 us" "p99 us" "max us" \
  "lockstep k/s" RTF "lockstep / floor"
for transport in udp shm; do
  profile=nanomrac_participant
  [[ $transport == shm ]] && profile=nanomrac_participant_shm
  for mode in open secured; do
    sec_ping="" sec_pong="" sec_launcher="" pki_arg=()
    if [[ $mode == secured ]]; then
      sec_ping="$W/pki:loop" sec_pong="$W/pki:plant" sec_launcher="$W/pki:launcher" pki_arg=(--dds-pki "$W/pki")
    fi
    NANOMRAC_DDS_SECURITY="$sec_pong" "$BIN/bench_daq_floor" pong "$D" "$profile" 2>"$W/pong.log" &
    pong=$!
    floor=$(NANOMRAC_DDS_SECURITY="$sec_ping" "$BIN/bench_daq_floor" ping "$D" "$profile" "$N" 2>"$W/ping.log") ||
      { echo "the floor's ping-pong failed: $(cat "$W/ping.log")" >&2; exit 1; }
    kill -TERM "$pong"; wait "$pong" 2>/dev/null || true; pong=""
    cat >"$W/run.yaml" <<YAML
experiment: {name: stationary-1, duration: $RUN_S}
loop: {clock: lockstep, daq: dds, estimator_timeout_ms: 10000}
dds: {transport: $transport}
YAML
    "$BIN/mrac" stack up --dir "$W/stack" --domain "$D" --config "$W/run.yaml" "${pki_arg[@]}" --timeout 120 2>"$W/up.log" ||
      { echo "the stack did not come up: $(cat "$W/up.log")" >&2; exit 1; }
    t0=$(date +%s.%N)
    NANOMRAC_DDS_SECURITY="$sec_launcher" "$BIN/mrac" ctl --domain "$D" --issuer daq-floor --timeout 600 run \
      --config "$W/run.yaml" --json >"$W/run.json" 2>"$W/ctl.log" || { echo "the run failed: $(tail -n 3 "$W/ctl.log")" >&2; exit 1; }
    t1=$(date +%s.%N)
    "$BIN/mrac" stack down --dir "$W/stack" 2>/dev/null
    /usr/bin/python3 - "$floor" "$W/run.json" "$t0" "$t1" "$transport" "$mode" <<'PY'
import json, sys
f, run = json.loads(sys.argv[1]), json.load(open(sys.argv[2]))
wall = float(sys.argv[4]) - float(sys.argv[3])
assert run["end"] == "completed", run
k_per_s = run["samples"] / wall
print("%-9s %-8s %12.0f %9.1f %9.1f %9.0f   %14.0f %6.2f   %.2f"
      % (sys.argv[5], sys.argv[6], f["per_s"], f["p50_us"], f["p99_us"], f["max_us"], k_per_s, k_per_s / 40000.0,
         k_per_s / f["per_s"]))
PY
  done
done
