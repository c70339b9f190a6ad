#!/usr/bin/env bash
# A discovery storm beside the daemons (issue 18: mrac-loop aborted in Fast DDS's PDP,
# "GUID_t::unknown() != remote_participant->m_guid"): tests/support/discovery_churn.cpp for
# SECONDS (participants that come and go announcing a 5 ms lease, some SIGKILLed), beside a
# configured loop, the estimator and the plant on an open loopback domain. Prints how often Fast
# DDS aborted the storm's own workers and the services, and whether every daemon is up after it
# (their crash supervisor restarts an aborted service: services/common/supervise.hpp).
# SUPERVISE=0 runs the daemons without it, to see the storm kill them. Numbers, not a test
# (Recovery.TheServicesSurviveADiscoveryStorm is the test).
#   tests/bench/discovery_storm.sh [SECONDS=30]     (open domain 77, loopback)
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-storm.XXXXXX")"
cd "$W" || exit 1
export NANOMRAC_DOMAIN=77 NANOMRAC_DDS_PROFILES=$ROOT/deploy/dds/profiles.xml NANOMRAC_SUPERVISE="${SUPERVISE:-1}"
unset NANOMRAC_DDS_SECURITY
$BIN/mrac-loop --config "$ROOT/deploy/configs/payload_step.yaml" --configure > loop.log 2>&1 & L=$!
$BIN/mrac-estimator > est.log 2>&1 & E=$!
$BIN/mrac-plant > plant.log 2>&1 & P=$!
sleep 2
"$BIN/discovery_churn" 77 "${1:-30}" 6 5 2> storm.log
echo "storm's own workers aborted: $(grep -c Assertion storm.log)"
echo "services restarted by their supervisor: $(cat loop.log est.log plant.log | grep -c 'restarting it')"
for x in "loop $L" "estimator $E" "plant $P"; do
  set -- $x
  kill -0 "$2" 2>/dev/null && echo "$1: up" || echo "$1: DEAD ($(grep -m1 Assertion "$W/${1/estimator/est}.log" | cut -c1-120))"
done
kill $L $E $P 2>/dev/null; wait 2>/dev/null
rm -rf "$W"
