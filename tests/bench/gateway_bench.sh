#!/usr/bin/env bash
# The gateway's benchmarks (docs/benchmarks.md): starts a lab stack whose loop runs the
# in-process twin in real time (no mrac-plant in the loop), then measures unary latency,
# full-rate streams to 1, 4 and 8 clients, and StartRun -> first sample.
#   tests/bench/gateway_bench.sh [SECONDS]     (default 60 per stream configuration)
# RT_CPU=N (issue 21, isolation on one machine): the loop's RT thread SCHED_FIFO 80 with
# locked memory alone on CPU N and the rest of the stack on the others (LAB_RT_CPU), and a
# bare timer loop with the same bootstrap on CPU N for SECONDS first, in the same run: the
# reference for the loop's late periods with the gateway and its clients. CLIENTS="1 4 8"
# (default) the stream configurations. SPIN_US=S (with RT_CPU): both loops wake S µs early and
# spin to the period's start (loop.rt.spin_us).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
SECONDS_PER="${1:-60}"
LAB="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-gwbench.XXXXXX")"
RT=""
if [[ -n ${RT_CPU:-} ]]; then
  RT=", rt: {priority: 80, lock_memory: true, spin_us: ${SPIN_US:-0}}"
  export LAB_RT_CPU="$RT_CPU"
  echo "bare timer loop, SCHED_FIFO 80 on CPU $RT_CPU, $SECONDS_PER s (nothing else of nanomrac running):"
  "$BIN/bare_timer" "$SECONDS_PER" 80 "$RT_CPU" "${SPIN_US:-0}"
fi
cat >"$LAB/realtime.yaml" <<YAML
experiment: {name: stationary-1}
loop: {clock: realtime, daq: twin$RT}
YAML
trap 'LAB_DIR=$LAB "$ROOT/deploy/lab.sh" down; rm -rf "$LAB"' EXIT
LAB_DIR="$LAB" NANOMRAC_LAB_PORT=0 LAB_CONFIG="$LAB/realtime.yaml" "$ROOT/deploy/lab.sh" up
# shellcheck disable=SC1091
. "$LAB/env"
# The gateway starts last; its daemon is a crash supervisor, the service (whose CPU counts) its child.
GATEWAY_PID="$(pgrep -P "$(tail -n 1 "$LAB/pids")")"
export GATEWAY_PID NANOMRAC_TOKEN_FILE="$NANOMRAC_OPERATOR_TOKEN_FILE"
"$BIN/bench_gateway" unary 5000
for n in ${CLIENTS:-1 4 8}; do "$BIN/bench_gateway" streams "$n" "$SECONDS_PER"; done
"$BIN/bench_gateway" first-sample 20
