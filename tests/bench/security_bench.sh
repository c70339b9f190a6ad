#!/usr/bin/env bash
# The cost of DDS Security (docs/benchmarks.md, "DDS Security"): the same runs through the
# daemons on loopback (plant, estimator, loop, recorder; `mrac ctl` as the launcher) with
# security off, sign (GMAC) and encrypt (AES-GCM), each mode on a fresh PKI and a domain of
# its own. Numbers, not a test.
#  1. lockstep real-time factor: RUNS runs of SECONDS of virtual time, DAQ over DDS
#     (every sample a loop -> plant -> loop round trip); factor = virtual / wall time of
#     `mrac ctl run`;
#  2. θc latency, estimator publish -> applied in the RT loop, p50 / p99: one realtime run
#     of RT_SECONDS at 40 kHz with the in-process twin (the loop's log2 histogram);
#  3. samples throughput: one freerun run of 10 s of samples (400 000, 2000 blocks) with the
#     in-process twin; the estimator and the recorder read every block (reliable, KEEP_ALL,
#     so the slowest reader paces the loop): samples per wall second.
#   tests/bench/security_bench.sh [SECONDS=1] [RUNS=3] [RT_SECONDS=4]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${NANOMRAC_BIN_DIR:-${BUILD_DIR:-$ROOT/build}/bin}"
SECS="${1:-1}"
RUNS="${2:-3}"
RT_SECS="${3:-4}"
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-secbench.XXXXXX")"
export NANOMRAC_DDS_PROFILES="$ROOT/deploy/dds/profiles.xml"
unset NANOMRAC_DISCOVERY_SERVERS NANOMRAC_DDS_SECURITY
pids=()
stop() {
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
  pids=()
}
trap 'stop; rm -rf "$W"' EXIT
half() { awk -v d="$1" 'BEGIN { print d / 2 }'; }
cat >"$W/lockstep.yaml" <<YAML
experiment: {name: payload-step, duration: $SECS, change_time: $(half "$SECS")}
loop: {clock: lockstep, daq: dds, daq_timeout_ms: 10000}
YAML
cat >"$W/realtime.yaml" <<YAML
experiment: {name: payload-step, duration: $RT_SECS, change_time: $(half "$RT_SECS")}
loop: {clock: realtime, daq: twin}
YAML
cat >"$W/freerun.yaml" <<YAML
experiment: {name: payload-step, duration: 10, change_time: 5}
loop: {clock: freerun, daq: twin}
YAML
wall() {  # wall OUT.json CONFIG: seconds of `mrac ctl run`
  local t0 t1
  t0=$(date +%s.%N)
  NANOMRAC_DDS_SECURITY=$(sec launcher) "$BIN/mrac" ctl --issuer bench --timeout 600 run --config "$2" --json >"$1" 2>"$W/ctl.log" ||
    { echo "the run of $2 failed: $(tail -n 2 "$W/ctl.log")" >&2; exit 1; }
  t1=$(date +%s.%N)
  awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", b - a }'
}
sec() { [[ $mode == off ]] || echo "$W/pki-$mode:$1"; }  # NANOMRAC_DDS_SECURITY of an identity ("": off)
median() { printf '%s\n' "$@" | sort -n | awk '{a[NR] = $1} END {print a[int((NR + 1) / 2)]}'; }
printf '%-8s | %-34s | %-22s | %s\n' mode "lockstep real-time factor (runs)" "θc latency p50 / p99" "freerun samples/s"
domain=229  # 230, 231, 232: no test uses them (tests: 1-229), so it may run beside the suite
for mode in off sign encrypt; do
  domain=$((domain + 1))
  export NANOMRAC_DOMAIN=$domain
  [[ $mode == off ]] || "$ROOT/deploy/make_dds_pki.sh" "$W/pki-$mode" --protection "$mode" 2>/dev/null
  # (simple commands in the background: $! is the program itself, which stop() ends)
  NANOMRAC_DDS_SECURITY=$(sec plant) "$BIN/mrac-plant" >"$W/$mode-plant.log" 2>&1 & pids+=($!)
  NANOMRAC_DDS_SECURITY=$(sec estimator) taskset -c 0 "$BIN/mrac-estimator" >"$W/$mode-estimator.log" 2>&1 & pids+=($!)
  NANOMRAC_DDS_SECURITY=$(sec recorder) "$BIN/mrac-recorder" --dir "$W/rec-$mode" >"$W/$mode-recorder.log" 2>&1 & pids+=($!)
  NANOMRAC_DDS_SECURITY=$(sec loop) "$BIN/mrac-loop" >"$W/$mode-loop.log" 2>&1 & pids+=($!)
  sleep 2
  factors=()
  for _ in $(seq "$RUNS"); do
    t=$(wall "$W/l.json" "$W/lockstep.yaml")
    factors+=("$(awk -v s="$SECS" -v t="$t" 'BEGIN { printf "%.3f", s / t }')")
  done
  wall "$W/rt.json" "$W/realtime.yaml" >/dev/null
  lat=$(/usr/bin/python3 -c 'import json,sys; l=json.load(open(sys.argv[1]))["theta_latency_us"]; print("%.0f / %.0f us" % (l["p50"], l["p99"]))' "$W/rt.json")
  t=$(wall "$W/f.json" "$W/freerun.yaml")
  thr=$(/usr/bin/python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print("%.0f (%d samples in %s s)" % (r["samples"] / float(sys.argv[2]), r["samples"], sys.argv[2]))' "$W/f.json" "$t")
  printf '%-8s | %-34s | %-22s | %s\n' "$mode" "$(median "${factors[@]}") (${factors[*]})" "$lat" "$thr"
  stop
done
