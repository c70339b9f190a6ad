#!/usr/bin/env bash
# The recorder's benchmark (docs/benchmarks.md): a 40 kHz real-time run (in-process twin,
# mrac-estimator over DDS) of SECONDS with mrac-recorder recording every topic; reports
# messages recorded against published (lost: goal 0), the recorder's CPU over the run
# (goal <= 10 % of a core), bytes per second of run, the zstd ratio (goal >= 3x), and the
# write throughput of each compression (the same messages re-chunked by `record recover`).
#   tests/bench/recorder_bench.sh [SECONDS]     (default 60)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
SECS="${1:-60}"
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-recbench.XXXXXX")"
# shellcheck source=deploy/stack_lease.sh
. "$ROOT/deploy/stack_lease.sh"
if [[ -z ${NANOMRAC_DOMAIN:-} ]]; then lease_domain NANOMRAC_DOMAIN || exit 1; fi
export NANOMRAC_DDS_PROFILES="$ROOT/deploy/dds/profiles.xml"
cat >"$W/realtime.yaml" <<YAML
experiment: {name: stationary-1, duration: $SECS}
loop: {clock: realtime, daq: twin}
YAML
pids=()
# Waits for its own children only: a bare `wait` also waits for the domain lease's helper,
# which ends only with this shell (the bench hung there after printing its figures).
cleanup() {
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  wait "${pids[@]}" 2>/dev/null || true
  rm -rf "$W"
}
trap cleanup EXIT
"$BIN/mrac-estimator" --config "$W/realtime.yaml" >"$W/estimator.log" 2>&1 & pids+=($!)
"$BIN/mrac-recorder" --no-supervise --config "$W/realtime.yaml" --dir "$W/rec" >"$W/recorder.log" 2>&1 & rec=$!; pids+=($rec)
"$BIN/mrac-loop" --config "$W/realtime.yaml" >"$W/loop.log" 2>&1 & pids+=($!)
sleep 3
ticks() { awk '{print $14 + $15}' "/proc/$1/stat"; }
hz=$(getconf CLK_TCK)
t0=$(ticks "$rec"); w0=$(date +%s.%N)
"$BIN/mrac" ctl --issuer bench --timeout 60 run --config "$W/realtime.yaml" --json >"$W/loop.json" 2>"$W/ctl.log" || true
sleep 3  # the file closes 2 s after the run's summary
t1=$(ticks "$rec"); w1=$(date +%s.%N)
kill -TERM "$rec"; wait "$rec" 2>/dev/null || true
file=$(ls "$W"/rec/run-*.mcap | head -n 1)
"$BIN/mrac" record info --json "$file" >"$W/info.json"
for c in zstd lz4 none; do
  s=$(date +%s.%N)
  "$BIN/mrac" record recover "$file" -o "$W/re-$c.mcap" --compression "$c" >/dev/null
  e=$(date +%s.%N)
  echo "$c $(awk -v a="$s" -v b="$e" 'BEGIN { print b - a }') $(stat -c %s "$W/re-$c.mcap")" >>"$W/recompress.txt"
done
/usr/bin/python3 - "$W" "$SECS" "$t0" "$t1" "$w0" "$w1" "$hz" <<'PY'
import json, re, sys
w, secs, t0, t1, w0, w1, hz = sys.argv[1], float(sys.argv[2]), *map(float, sys.argv[3:])
loop, info = json.load(open(w + "/loop.json")), json.load(open(w + "/info.json"))
log = open(w + "/recorder.log").read()
m = re.findall(r"(\d+) messages written, (\d+) lost", log)
ch = {c["topic"]: c["messages"] for c in info["channels"]}
pub = loop["data_plane"]["blocks_published"]
print(f"run: {loop['samples']} samples ({secs:.0f} s at 40 kHz, realtime), loop published {pub} sample blocks; "
      f"overruns {loop.get('overruns', loop.get('timing', {}).get('overruns', '?'))}")
print(f"recorded: samples {ch.get('nanomrac/samples')} blocks (published {pub}), theta_c {ch.get('nanomrac/theta_c')} "
      f"(estimates: {ch.get('nanomrac/estimates', 'with theta_c')}), all topics {info['messages']} messages; recorder lost "
      f"{m[-1][1] if m else '?'} (written {m[-1][0] if m else '?'})")
cpu = (t1 - t0) / hz / (w1 - w0)
print(f"recorder CPU over the run: {100 * cpu:.1f} % of a core ({(t1 - t0) / hz:.2f} s in {w1 - w0:.1f} s)")
c = info["chunks"]
dur = info["duration_s"]
print(f"file: {info['file_size']} bytes for {dur:.1f} s of messages = {info['file_size'] / secs / 1024:.0f} KiB per second of run; "
      f"zstd (level 3) {c['uncompressed_bytes']} -> {c['compressed_bytes']} bytes: ratio {c['ratio']:.2f}")
for line in open(w + "/recompress.txt"):
    name, t, size = line.split()
    print(f"re-chunk with {name:4}: {c['uncompressed_bytes'] / float(t) / 1e6:7.1f} MB/s of messages (read + write), "
          f"{int(size)} bytes, ratio {c['uncompressed_bytes'] / int(size):.2f}")
PY
