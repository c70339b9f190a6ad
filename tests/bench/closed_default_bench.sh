#!/usr/bin/env bash
# What closing the domain by default costs the main job's run through the services
# (docs/benchmarks.md, "Closed by default"): deploy/launch.sh of the paper's payload-change
# experiment (10 s of virtual time, lockstep, recorded, reported) with DDS_SECURITY=0 (open,
# loopback) and 1 (the default), alternating, ROUNDS times each; prints each wall time, the
# lockstep real-time factor (10 s / the time `mrac ctl run` took), and the ratio of the medians.
# Numbers, not a test.
#   tests/bench/closed_default_bench.sh [ROUNDS=2]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
ROUNDS="${1:-2}"
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-closedbench.XXXXXX")"
trap 'rm -rf "$W"' EXIT
declare -A wall run
for i in $(seq "$ROUNDS"); do
  for sec in 0 1; do
    out="$W/$sec-$i"
    t0=$(date +%s.%N)
    DDS_SECURITY=$sec OUT_DIR="$out" "$ROOT/deploy/launch.sh" >"$out.log" 2>&1 || { echo "launch.sh failed:"; tail "$out.log"; exit 1; }
    t1=$(date +%s.%N)
    wall[$sec]+="$(echo "$t1 - $t0" | bc) "
    # mrac ctl run's own time: from its log's first to its last line is not kept; use the
    # loop's log: the run's start and end stamps.
    r=$(/usr/bin/python3 - "$out/loop.log" <<'PY'
import re, sys, datetime
t = [datetime.datetime.strptime(m, "%Y-%m-%d %H:%M:%S.%f") for m in
     re.findall(r"^\[(\S+ \S+)\].*(?:active \(run|run \d+ completed)", open(sys.argv[1]).read(), re.M)]
print("%.2f" % (t[-1] - t[0]).total_seconds())
PY
)
    run[$sec]+="$r "
  done
done
med() { tr ' ' '\n' | grep . | sort -g | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }
for sec in 0 1; do
  name=$([[ $sec == 1 ]] && echo "closed (DDS Security, the default)" || echo "open (DDS_SECURITY=0, loopback)")
  printf '%-38s launch.sh wall s: %s | the 10 s run took s: %s | real-time factor (median) %.3f\n' "$name" \
    "${wall[$sec]}" "${run[$sec]}" "$(echo "10 / $(echo "${run[$sec]}" | med)" | bc -l)"
done
printf 'ratio of the median wall times (closed / open): %.2f\n' \
  "$(echo "$(echo "${wall[1]}" | med) / $(echo "${wall[0]}" | med)" | bc -l)"
