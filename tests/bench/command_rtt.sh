#!/usr/bin/env bash
# Command round trips (configure, start run, stop run: publish -> reply) against mrac-loop
# and mrac-estimator on a private domain on loopback. Numbers, not a test. Usage: tests/bench/command_rtt.sh [cycles=100]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
# shellcheck source=deploy/stack_lease.sh
. "$ROOT/deploy/stack_lease.sh"
if [[ -z ${NANOMRAC_DOMAIN:-} ]]; then lease_domain NANOMRAC_DOMAIN || exit 1; fi
export NANOMRAC_DDS_PROFILES="$ROOT/deploy/dds/profiles.xml"
OUT="$(mktemp -d)"
"$BIN/mrac-estimator" 2>"$OUT/est.log" & est=$!
"$BIN/mrac-loop" 2>"$OUT/loop.log" & loop=$!
trap 'kill -TERM $loop $est 2>/dev/null; wait; rm -rf "$OUT"' EXIT
"$BIN/bench_commands" "${1:-100}"
