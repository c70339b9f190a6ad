#!/usr/bin/env bash
# The web panel's cost (docs/web.md, docs/benchmarks.md): a lab stack whose loop runs the
# in-process twin in real time, a run until stopped, then the gateway's CPU (its service
# process, /proc) and the loop's late periods over SECONDS with no panel open, and over SECONDS
# with N panels open in headless Chromium (tests/support/web_panel/panel_check.cjs hold), side
# by side in the same run. Each panel's frame rate and its lost samples too.
#   tests/bench/web_panel_bench.sh [SECONDS] [N]      (default 20 s, 10 panels)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BUILD="${BUILD_DIR:-$ROOT/build}"
BIN="$BUILD/bin"
SECS="${1:-20}"
N="${2:-10}"
LAB="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-webbench.XXXXXX")"
cat >"$LAB/realtime.yaml" <<YAML
experiment: {name: stationary-1}
loop: {clock: realtime, daq: twin}
YAML
trap 'LAB_DIR=$LAB "$ROOT/deploy/lab.sh" down; rm -rf "$LAB"' EXIT
LAB_DIR="$LAB" NANOMRAC_LAB_PORT=0 NANOMRAC_LAB_WEB_PORT=0 LAB_CONFIG="$LAB/realtime.yaml" "$ROOT/deploy/lab.sh" up
# shellcheck disable=SC1091
. "$LAB/env"
GATEWAY_PID="$(pgrep -P "$(tail -n 1 "$LAB/pids")")"
cpu() { awk '{print $14 + $15}' "/proc/$GATEWAY_PID/stat"; }  # utime + stime, clock ticks
late() { "$BIN/mrac" lab status --json | /usr/bin/python3 -c 'import json,sys; s=json.load(sys.stdin); h=[int(x) for x in s["counters"]["late_histogram"]]; print(sum(h[6:]), sum(h))'; }  # >= 50 us late, of all
lease=$("$BIN/mrac" lab lease acquire --ttl 600)
"$BIN/mrac" lab run start --preset stationary-1 --duration 0 >/dev/null
running() { "$BIN/mrac" lab status --json | /usr/bin/python3 -c 'import json,sys; s=json.load(sys.stdin); sys.exit(0 if s.get("run_active") and int(s["counters"]["k"]) > 40000 else 1)'; }
for _ in $(seq 300); do running && break; sleep 0.1; done  # the run a second in, 30 s the bound
running || { echo "the run did not start within 30 s" >&2; exit 1; }
measure() {  # label: CPU % of one core and late periods over SECS
  local c0 c1 l0 l1 hz
  hz=$(getconf CLK_TCK)
  read -r l0a l0b < <(late); c0=$(cpu)
  sleep "$SECS"
  c1=$(cpu); read -r l1a l1b < <(late)
  /usr/bin/python3 -c "import sys; c=(int(sys.argv[2])-int(sys.argv[1]))/float(sys.argv[3])/float(sys.argv[4])*100; \
late=int(sys.argv[5])-int(sys.argv[6]); total=int(sys.argv[7])-int(sys.argv[8]); \
print('%-16s gateway %.1f %% of a core; the loop: %d of %d periods >= 50 us late (%.3f %%)' % (sys.argv[9], c, late, total, 100.0*late/max(total,1)))" \
    "$c0" "$c1" "$hz" "$SECS" "$l1a" "$l0a" "$l1b" "$l0b" "$1"
}
measure "no panel"
NANOMRAC_WEB_TOKEN="$(cat "$NANOMRAC_VIEWER_TOKEN_FILE")" NODE_PATH="$BUILD/npm/web_panel/node_modules" \
  node "$ROOT/tests/support/web_panel/panel_check.cjs" hold "${NANOMRAC_WEB_URL%/}" - "$LAB/hold.json" - "$N" $((SECS + 5)) &
holder=$!
for _ in $(seq 600); do [[ -f $LAB/hold.json.ready ]] && break; sleep 0.1; done
measure "$N panels"
wait "$holder" || true
/usr/bin/python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print("panels:", r.get("error") or ", ".join("%d frames/s, %d samples lost" % (p["fps"], p["lost"]) for p in r["pages"]))' "$LAB/hold.json"
"$BIN/mrac" lab run stop >/dev/null || true
"$BIN/mrac" lab lease release "$lease" >/dev/null || true
