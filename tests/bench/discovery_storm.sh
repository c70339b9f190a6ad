#!/usr/bin/env bash
# A discovery storm beside a configured loop (issue 18: mrac-loop aborted once in Fast DDS's
# PDP, "GUID_t::unknown() != remote_participant->m_guid", during a flood of commands seconds
# after a participant left): ROUNDS rounds of 20 `mrac ctl status` participants joining and
# leaving and 10 clients commanding that are SIGKILLed 0.3 s in (participants that vanish
# mid-exchange). Prints whether the loop is alive after it. A reproduction attempt, not a test.
#   tests/bench/discovery_storm.sh [ROUNDS=15]     (open domain 77, loopback)
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
W="$(mktemp -d /tmp/nanomrac-storm.XXXXXX)"
cd "$W" || exit 1
export NANOMRAC_DOMAIN=77 NANOMRAC_DDS_PROFILES=$ROOT/deploy/dds/profiles.xml
unset NANOMRAC_DDS_SECURITY
$BIN/mrac-loop --config $ROOT/deploy/configs/payload_step.yaml --configure > loop.log 2>&1 & L=$!
$BIN/mrac-estimator > est.log 2>&1 & E=$!
sleep 2
for round in $(seq 1 "${1:-15}"); do
  for i in $(seq 1 20); do $BIN/mrac ctl --timeout 2 --issuer storm$i status >/dev/null 2>&1 & done
  # commands from clients that exit at once (participants leaving mid-exchange)
  for i in $(seq 1 10); do timeout -s KILL 0.3 $BIN/mrac ctl --timeout 1 --issuer k$i clear-fault >/dev/null 2>&1 & done
  wait $(jobs -p | grep -v -e "^$L$" -e "^$E$")
  kill -0 $L || { echo "LOOP DIED in round $round"; tail -5 loop.log; break; }
done
kill -0 $L && echo "loop alive after the storm"
kill $L $E; wait 2>/dev/null
rm -rf "$W"
