#!/usr/bin/env bash
# The deployment's benchmark (docs/benchmarks.md), as root:
#  1. lockstep real-time factor across network namespaces (tests/deploy/netns_lib.sh:
#     plant | loop + estimator + discovery server | recorder), without loss and with 1 %
#     and 5 % random loss on every link: RUNS runs of SECONDS of virtual time each;
#  2. with --compose: the compose test (tests/deploy/compose.sh) once, for the image size,
#     the image build, the time until the stack is healthy and the test's total.
#   tests/bench/deploy_bench.sh [SECONDS] [RUNS] [--compose]     (default 1 s, 3 runs)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${NANOMRAC_BIN_DIR:-${BUILD_DIR:-$ROOT/build}/bin}"
SECS="${1:-1}"
RUNS="${2:-3}"
COMPOSE=0
[[ ${3:-} == --compose ]] && COMPOSE=1
NETNS_TEST=deploybench
# shellcheck source=tests/deploy/netns_lib.sh
. "$ROOT/tests/deploy/netns_lib.sh"
netns_stack
cat >"$W/run.yaml" <<YAML
experiment: {name: payload-step, duration: $SECS, change_time: $(awk -v d="$SECS" 'BEGIN { print d / 2 }')}
loop: {clock: lockstep, daq: dds, daq_timeout_ms: 10000, estimator_timeout_ms: 15000}
YAML
sleep 2
echo "lockstep across namespaces, $SECS s of virtual time per run, $RUNS runs (real-time factor = virtual / wall)"
for pct in 0 1 5; do
  netns_loss "$pct"
  factors=()
  for r in $(seq "$RUNS"); do
    t0=$(date +%s.%N)
    in_ns "$G" "$BIN/mrac" ctl --issuer bench --timeout 600 run --config "$W/run.yaml" --json >"$W/r.json" 2>"$W/r.log" ||
      fail "run at $pct % loss: $(tail -n 2 "$W/r.log")"
    t1=$(date +%s.%N)
    factors+=("$(awk -v a="$t0" -v b="$t1" -v s="$SECS" 'BEGIN { printf "%.3f", s / (b - a) }')")
  done
  n=$( ((pct)) && netns_dropped || echo 0)
  netns_loss 0
  printf '  %d %% loss: real-time factor %s (runs: %s); %s packets dropped\n' "$pct" \
    "$(printf '%s\n' "${factors[@]}" | sort -n | awk '{a[NR] = $1} END {print a[int((NR + 1) / 2)]}')" "${factors[*]}" "$n"
done
if ((COMPOSE)); then
  echo "the compose test (tests/deploy/compose.sh):"
  "$ROOT/tests/deploy/compose.sh" 2>&1 | grep -E "image |healthy|wall|cleaned up|PASS|FAIL" | sed 's/^/  /'
fi
