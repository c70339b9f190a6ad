#!/usr/bin/env bash
# Network faults on the links between the hosts of tests/deploy/netns_lib.sh (plant |
# loop + estimator + discovery server | recorder + client), made with nftables in the
# bridge's namespace (the kernel has no netem here):
#  1. 1 % and 5 % random packet loss on every link: a lockstep run still equals the offline
#     run bit for bit — the DAQ's own retransmission (best-effort topic, the loop re-sends
#     an unanswered command after 20 ms) and the reliable topics' repair (the recording
#     holds every block the loop published; replay is identical);
#  2. the plant's link cut for 2 s mid-run: within the loop's DAQ timeout (10 s here) the
#     run waits and recovers, still bit for bit; with a 1 s timeout it faults cleanly
#     ("DAQ timeout"), the fault clears, the next run completes. Nothing hangs.
# Exit 0 pass, 1 fail, 77 skip (not root / no namespaces).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${NANOMRAC_BIN_DIR:-$ROOT/build/bin}"
NETNS_TEST=netfaults
# shellcheck source=tests/deploy/netns_lib.sh
. "$ROOT/tests/deploy/netns_lib.sh"

export NANOMRAC_DISCOVERY_SERVERS="$NET.2:11811"
start "$C" discovery fast-discovery-server -i 0 -l "$NET.2" -p 11811 -b
sleep 1
start "$P" plant "$BIN/mrac-plant"
start "$C" estimator "$BIN/mrac-estimator"
start "$C" loop "$BIN/mrac-loop"
start "$G" recorder "$BIN/mrac-recorder" --dir "$W/rec" --no-sync
yaml() {  # yaml NAME DURATION DAQ_TIMEOUT_MS
  cat >"$W/$1.yaml" <<YAML
experiment: {name: payload-step, duration: $2, change_time: $(awk -v d="$2" 'BEGIN { print d / 2 }')}
loop: {clock: lockstep, daq: dds, daq_timeout_ms: $3, estimator_timeout_ms: 15000}
YAML
}
loss() {  # loss PERCENT (0: none): every forwarded unicast packet dropped with that chance
  ip netns exec "$SW" nft delete table bridge nmloss 2>/dev/null || true
  [[ $1 -eq 0 ]] && return 0
  ip netns exec "$SW" nft -f - <<NFT
table bridge nmloss {
  chain forward {
    type filter hook forward priority 10; policy accept;
    ip daddr $NET.0/24 numgen random mod 100 < $1 counter drop
  }
}
NFT
}
dropped() { ip netns exec "$SW" nft list table bridge nmloss | sed -n 's/.*packets \([0-9]*\).*/\1/p'; }
ctl() { in_ns "$G" "$BIN/mrac" ctl --issuer netfaults --timeout 180 "$@"; }
# equal NAME RUNJSON OFFLINEJSON: the run completed with the offline tracking, and its
# recording holds every block and replays identically.
equal() {
  local name=$1
  /usr/bin/python3 - "$W/$name.json" "$W/$name.offline.json" <<'PY' || fail "$name differs from the offline run"
import json, sys
run, off = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
assert run["end"] == "completed", (run["end"], run.get("reason"))
assert run["tracking"]["rmse_um"] == off["tracking"]["rmse_um"], (run["tracking"], off["tracking"])
PY
  sleep 3  # the recorder closes the run's file 2 s after its summary
  local id file
  id=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["run_id"])' "$W/$name.json")
  file=$(ls "$W"/rec/run-$(printf '%06d' "$id")-*.mcap) || fail "$name: no recording"
  "$BIN/mrac" report "$file" --json >"$W/$name.report.json"
  "$BIN/mrac" replay "$file" --expect-identical --json >"$W/$name.replay.json" || fail "$name: replay not identical"
  /usr/bin/python3 - "$W/$name.report.json" <<'PY' || fail "$name: the recording lost sample blocks"
import json, sys
r = json.load(open(sys.argv[1]))
assert r["summary"]["blocks_recorded"] == r["summary"]["blocks_published"], r["summary"]
assert r["sample_gaps"] == 0
PY
}
run_case() {  # run_case NAME: configure + run NAME.yaml, offline run of it
  "$BIN/mrac" sim --config "$W/$1.yaml" --json --no-progress >"$W/$1.offline.json"
  ctl run --config "$W/$1.yaml" --json >"$W/$1.json" 2>"$W/$1.ctl.log" || true
}

for pct in 1 5; do
  echo "1. $pct % random loss on every link"
  yaml "loss$pct" 0.25 10000
  loss "$pct"
  t0=$(date +%s.%N)
  run_case "loss$pct"
  t1=$(date +%s.%N)
  n=$(dropped)
  loss 0
  equal "loss$pct"
  echo "   $pct %: $n packets dropped; the run (10 000 samples) equals the offline run, recorded completely; $(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.1f", b - a }') s"
  [[ ${n:-0} -gt 0 ]] || fail "the loss rule dropped nothing: the test proves nothing"
done

echo "2. the plant's link cut for 2 s"
yaml cut 1.0 10000
"$BIN/mrac" sim --config "$W/cut.yaml" --json --no-progress >"$W/cut.offline.json"
ctl run --config "$W/cut.yaml" --json >"$W/cut.json" 2>"$W/cut.ctl.log" &
run_pid=$!; pids+=($run_pid)
for _ in $(seq 100); do grep -q "started" "$W/cut.ctl.log" 2>/dev/null && break; sleep 0.1; done
sleep 1
ip -n "$SW" link set "b$P" down
sleep 2
ip -n "$SW" link set "b$P" up
wait "$run_pid" || true
equal cut
echo "   with a 10 s DAQ timeout: the run waited and completed, equal to the offline run"

yaml cutfault 3.0 1000
ctl run --config "$W/cutfault.yaml" --json >"$W/cutfault.json" 2>"$W/cutfault.ctl.log" &
run_pid=$!; pids+=($run_pid)
for _ in $(seq 100); do grep -q "started" "$W/cutfault.ctl.log" 2>/dev/null && break; sleep 0.1; done
sleep 1
ip -n "$SW" link set "b$P" down
t0=$(date +%s.%N)
set +e
wait "$run_pid"
rc=$?
set -e
t1=$(date +%s.%N)
ip -n "$SW" link set "b$P" up
[[ $rc -eq 3 ]] || fail "with a 1 s DAQ timeout the run should end in fault (mrac ctl exit 3), got $rc"
/usr/bin/python3 - "$W/cutfault.json" <<'PY' || fail "the fault is not the DAQ timeout"
import json, sys
r = json.load(open(sys.argv[1]))
assert r["end"] == "fault" and "DAQ timeout" in r["reason"], (r["end"], r["reason"])
print("   with a 1 s DAQ timeout: fault '%s'" % r["reason"])
PY
echo "   ... the run ended $(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.2f", b - a }') s after the cut"
sleep 5  # the plant's link is back; its lease renewed
ctl clear-fault >/dev/null || fail "the fault did not clear"
yaml after 0.25 10000
run_case after
equal after
echo "   after clear-fault the next run completes, equal to the offline run"
echo "PASS"
