#!/usr/bin/env bash
# The gateway's benchmarks (docs/benchmarks.md): starts a lab stack whose loop runs the
# in-process twin in real time (no mrac-plant in the loop), then measures unary latency,
# full-rate streams to 1, 4 and 8 clients, and StartRun -> first sample.
#   tests/bench/gateway_bench.sh [SECONDS]     (default 60 per stream configuration)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
SECONDS_PER="${1:-60}"
LAB="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-gwbench.XXXXXX")"
cat >"$LAB/realtime.yaml" <<YAML
experiment: {name: stationary-1}
loop: {clock: realtime, daq: twin}
YAML
trap 'LAB_DIR=$LAB "$ROOT/deploy/lab.sh" down; rm -rf "$LAB"' EXIT
LAB_DIR="$LAB" NANOMRAC_LAB_PORT=0 LAB_CONFIG="$LAB/realtime.yaml" "$ROOT/deploy/lab.sh" up
# shellcheck disable=SC1091
. "$LAB/env"
# The gateway starts last; its daemon is a crash supervisor, the service (whose CPU counts) its child.
GATEWAY_PID="$(pgrep -P "$(tail -n 1 "$LAB/pids")")"
export GATEWAY_PID NANOMRAC_TOKEN_FILE="$NANOMRAC_OPERATOR_TOKEN_FILE"
"$BIN/bench_gateway" unary 5000
for n in 1 4 8; do "$BIN/bench_gateway" streams "$n" "$SECONDS_PER"; done
"$BIN/bench_gateway" first-sample 20
