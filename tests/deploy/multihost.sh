#!/usr/bin/env bash
# Multi-host DDS without multicast (docs/deploy.md), for real: three network namespaces
# joined by veth pairs through a bridge in a fourth that drops every multicast packet
# (nftables in the bridge's namespace: a network that drops multicast), the
# plant in one, loop + estimator (and the Fast DDS discovery server) in another, the
# recorder and the client in the third, found through the discovery server
# (dds.discovery_servers / $NANOMRAC_DISCOVERY_SERVERS). Checks:
#  1. without the server nobody finds anybody (multicast discovery cannot cross);
#  2. a lockstep run through it equals the offline run bit for bit (every recorded ADC
#     sample, the tracking, the estimates), recorded completely;
#  3. one of the two discovery servers (-i 0 beside the loop, -i 1 beside the recorder,
#     both listed by every participant) killed and restarted mid-run: the run goes on to
#     the same result (established peers keep talking), and a participant started after
#     the restart finds the loop. Two, as docs/deploy.md advises: with a single server,
#     Fast DDS 2.9 does not always relay the endpoints of the participants it restored from
#     its backup file (-b) to one that joins after its restart (upstream issues #2534,
#     #5872; here 2 of 5 tries found nobody within 20 s, 2026-12-18).
# Needs root (namespaces); addresses in 198.18.0.0/15 only. Everything it makes —
# processes (by pid), namespaces (and with them the veths and the bridge), files — is
# removed on exit. Exit 0 pass, 1 fail, 77 skip (not root).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${NANOMRAC_BIN_DIR:-$ROOT/build/bin}"
NETNS_TEST=multihost
# shellcheck source=tests/deploy/netns_lib.sh
. "$ROOT/tests/deploy/netns_lib.sh"
cat >"$W/run.yaml" <<YAML
experiment: {name: payload-step, duration: 1.0, change_time: 0.5}
loop: {clock: lockstep, daq: dds, daq_timeout_ms: 10000, estimator_timeout_ms: 15000}
YAML

echo "1. multicast discovery cannot cross the namespaces"
stack_up stack0 --services loop --netns "loop:$C" --arg loop:--config --arg "loop:$W/run.yaml"
set +e
in_ns "$G" "$BIN/mrac" ctl --timeout 4 status >/dev/null 2>"$W/status0.log"
rc=$?
set -e
[[ $rc -eq 5 ]] || fail "a client in another namespace found the loop without a discovery server (exit $rc)"
"$BIN/mrac" stack down --dir "$W/stack0" 2>"$W/down0.log" || fail "the first loop's stack did not stop cleanly: $(cat "$W/down0.log")"

echo "2. through the discovery server: a lockstep run equals the offline run"
export NANOMRAC_DISCOVERY_SERVERS="0@$NET.2:11811,1@$NET.3:11811"
start "$C" discovery fast-discovery-server -i 0 -l "$NET.2" -p 11811 -b -x "$DS_PROFILE"
start "$G" discovery1 fast-discovery-server -i 1 -l "$NET.3" -p 11811 -b -x "$DS_PROFILE"
wait_bound "$C" 11811
wait_bound "$G" 11811
stack_up stack --services plant,estimator,loop,recorder --netns "plant:$P" --netns "estimator:$C" --netns "loop:$C" \
  --netns "recorder:$G" --recordings "$W/rec" --arg recorder:--no-sync --arg loop:--config --arg "loop:$W/run.yaml"
in_ns "$G" "$BIN/mrac" ctl --timeout 120 --issuer multihost run --config "$W/run.yaml" --json >"$W/run1.json" 2>"$W/ctl1.log" ||
  fail "the run through the discovery server did not complete"
"$BIN/mrac" sim --config "$W/run.yaml" --json --no-progress --csv "$W/offline.csv" >"$W/offline.json"
run1=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["run_id"])' "$W/run1.json")
wait_closed "$run1"
rec1=$(ls "$W"/rec/run-$(printf '%06d' "$run1")-*.mcap)
"$BIN/mrac" record export "$rec1" --topic nanomrac/samples --csv -o "$W/rec1.csv" 2>/dev/null
"$BIN/mrac" replay "$rec1" --expect-identical --json >"$W/replay1.json" || fail "replay of the recording is not identical"
/usr/bin/python3 - "$W" <<'PY' || fail "the distributed run differs from the offline run"
import csv, json, sys
w = sys.argv[1]
run, off = json.load(open(w + "/run1.json")), json.load(open(w + "/offline.json"))
assert run["end"] == "completed", run["end"]
assert run["tracking"]["rmse_um"] == off["tracking"]["rmse_um"], (run["tracking"], off["tracking"])
assert run["data_plane"]["ring_drops"] == 0
y_off = [float(r["y_um"]) for r in csv.DictReader(open(w + "/offline.csv"))]
y_rec = {int(r["k"]): float(r["y"]) for r in csv.DictReader(open(w + "/rec1.csv")) if int(r["run_id"]) == run["run_id"]}
assert len(y_rec) == len(y_off) == run["samples"], (len(y_rec), len(y_off), run["samples"])
bad = sum(1 for k, v in enumerate(y_off) if y_rec[k] != v)
assert bad == 0, "%d ADC samples differ" % bad
rep = json.load(open(w + "/replay1.json"))
fin = off["estimates"]["final"]
assert rep["final_recorded"] == {"b0": fin["b0"], "a1": fin["a1"], "a0": fin["a0"]}, (rep["final_recorded"], fin)
print("   run %d: %d samples equal to the offline run bit for bit, RMSE %.17g um, %d estimates replayed identically"
      % (run["run_id"], len(y_rec), run["tracking"]["rmse_um"], rep["identical"]))
PY

echo "3. a discovery server killed and restarted during a run (the other one stays)"
sed -i 's/duration: 1.0/duration: 6.0/' "$W/run.yaml"  # long enough to span the restart (3 s of wall from the kill) on an idle machine
"$BIN/mrac" sim --config "$W/run.yaml" --json --no-progress >"$W/offline2.json"
in_ns "$G" "$BIN/mrac" ctl --timeout 180 --issuer multihost run --config "$W/run.yaml" --json >"$W/run2.json" 2>"$W/ctl2.log" &
run_pid=$!; pids+=($run_pid)
wait_k 40000  # 1 s into the run (its own clock), server 0 is killed, and restarted 2 s later
kill -KILL "$pid_discovery"; wait "$pid_discovery" 2>/dev/null || true
for p in $(ip netns pids "$C"); do
  [[ $(cat "/proc/$p/comm" 2>/dev/null) != fast-discovery* ]] || fail "discovery server 0 survived SIGKILL"
done
sleep 2  # the experiment: server 0 stays dead for 2 s
start "$C" discovery fast-discovery-server -i 0 -l "$NET.2" -p 11811 -b -x "$DS_PROFILE"
wait_bound "$C" 11811
kill -0 "$pid_discovery" 2>/dev/null || fail "the discovery server did not restart"
kill -0 "$run_pid" 2>/dev/null || fail "the run was over before server 0 was back: the restart was not during the run"
wait "$run_pid" || fail "the run did not survive the discovery server's restart"
/usr/bin/python3 - "$W" <<'PY' || fail "the run across the restart differs from the offline run"
import json, sys
w = sys.argv[1]
run, off = json.load(open(w + "/run2.json")), json.load(open(w + "/offline2.json"))
assert run["end"] == "completed", run["end"]
assert run["tracking"]["rmse_um"] == off["tracking"]["rmse_um"], (run["tracking"], off["tracking"])
print("   run %d across the restart: completed, RMSE %.17g um = offline" % (run["run_id"], run["tracking"]["rmse_um"]))
PY
in_ns "$G" "$BIN/mrac" ctl --timeout 20 status >"$W/status2.json" 2>"$W/status2.log" ||
  fail "a participant started after the restart did not find the loop"
echo "   a new participant found the loop through the discovery servers"
echo "PASS"
