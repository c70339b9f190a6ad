#!/usr/bin/env bash
# What a killed peer does to the survivors, per transport (issue 21, "the transport where it
# pays"; docs/benchmarks.md): Debian's Fast DDS 2.9 can abort a process when a shared-memory
# peer dies. For each transport (dds.transport udp, shm) and TRIALS times per victim: a
# lockstep stack of `mrac stack` (plant, estimator, loop on the DDS DAQ) runs a run until
# stopped; once the run is 20 000 samples in, the victim (plant, estimator or loop, in turn) is
# SIGKILLed mid-traffic; once the loop has reacted (a plant killed: its DAQ timeout's fault;
# an estimator killed: "estimator ... lost" in its log) the survivors are watched for
# WATCH_S seconds (default 3: the experiment's window) and looked at: does each still run,
# did any abort (an exit code, or Fast DDS's "Assertion", an abort or a segfault in its
# log), what does the loop say?
# Numbers, not a test. Usage: tests/bench/shm_peer_kill.sh [TRIALS=5]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
TRIALS="${1:-5}"
export NANOMRAC_DDS_PROFILES="$ROOT/deploy/dds/profiles.xml"
# shellcheck source=deploy/stack_lease.sh
. "$ROOT/deploy/stack_lease.sh"
# shellcheck source=tests/support/wait.sh
. "$ROOT/tests/support/wait.sh"
lease_domain D || exit 1
WATCH_S="${WATCH_S:-3}"
# loop_field FIELD: the loop's status field (empty when it does not answer).
loop_field() {
  "$BIN/mrac" ctl --domain "$D" --issuer shm-kill --timeout 5 status 2>/dev/null |
    /usr/bin/python3 -c "import json,sys; print(json.load(sys.stdin).get('$1', ''))" 2>/dev/null
}
under_way() { local k; k=$(loop_field k); [[ -n $k ]] && ((k >= 20000)); }
faulted() { [[ $(loop_field state) == fault ]]; }
estimator_lost() { grep -q "estimator .* lost" "$S"/logs/loop.log 2>/dev/null; }
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-shmkill.XXXXXX")"
cleanup() {
  stacks_down "$W"
  rm -rf "$W"
  # What the SIGKILLed processes left in /dev/shm (segments and ports no process holds).
  if command -v fastdds >/dev/null; then fastdds shm clean >/dev/null 2>&1 || true; fi
}
trap cleanup EXIT
printf '%-9s %-10s %6s  %-28s %-14s %s\n' transport victim trial "survivors running" "aborts (logs)" "the loop's state"
for transport in udp shm; do
  for trial in $(seq 1 "$TRIALS"); do
   for victim in plant estimator loop; do
    cat >"$W/run.yaml" <<YAML
experiment: {name: stationary-1, duration: 0}
loop: {clock: lockstep, daq: dds, estimator_timeout_ms: 3000, daq_timeout_ms: 500}
dds: {transport: $transport}
YAML
    S="$W/stack-$transport-$victim-$trial"
    "$BIN/mrac" stack up --dir "$S" --domain "$D" --config "$W/run.yaml" --timeout 120 >/dev/null 2>"$W/up.log" ||
      { echo "the stack did not come up: $(cat "$W/up.log")" >&2; exit 1; }
    "$BIN/mrac" ctl --domain "$D" --issuer shm-kill --timeout 60 configure --config "$W/run.yaml" >/dev/null 2>&1
    "$BIN/mrac" ctl --domain "$D" --issuer shm-kill --timeout 60 start --config "$W/run.yaml" >/dev/null 2>&1
    wait_until "the run 20 000 samples in" 60 under_way || exit 1
    "$BIN/mrac" stack kill --dir "$S" --signal KILL "$victim" >/dev/null 2>&1 || true
    case $victim in
      plant) wait_until "the loop's fault after its plant was killed" 30 faulted || true ;;
      estimator) wait_until "the loop to declare its estimator lost" 30 estimator_lost || true ;;
    esac
    sleep "$WATCH_S"  # the experiment's window: do the survivors outlive the victim
    status=$("$BIN/mrac" stack status --dir "$S" 2>/dev/null || true)
    state=$("$BIN/mrac" ctl --domain "$D" --issuer shm-kill --timeout 5 status 2>/dev/null || echo '{}')
    aborts=$(grep -hciE "assertion|aborted|segmentation|core dumped" "$S"/logs/*.log 2>/dev/null | paste -sd+ | bc || true)
    /usr/bin/python3 - "$status" "$transport" "$victim" "$trial" "$state" "${aborts:-0}" <<'PY'
import json, sys
st, transport, victim, trial, state, aborts = sys.argv[1:]
try:
    svc = {s["name"]: s for s in json.loads(st)["services"]}
except Exception:
    svc = {}
surv = [n for n in ("plant", "estimator", "loop") if n != victim]
run = [n for n in surv if svc.get(n, {}).get("runs")]
dead = [f"{n} exit {svc.get(n, {}).get('exit', '?')}" for n in surv if n not in run]
try:
    s = json.loads(state)
    state = f"{s.get('state', '?')}: {s.get('reason', '')[:70]}"
except Exception:
    state = "no answer"
print(f"{transport:9} {victim:10} {trial:>6}  {(f'{len(run)} of {len(surv)}' + (' (' + ', '.join(dead) + ')' if dead else '')):28} {aborts:14} {state}")
PY
    "$BIN/mrac" stack down --dir "$S" >/dev/null 2>&1 || true
   done
  done
done
