#!/usr/bin/env bash
# Security.ClosedDomain: DDS Security on the services (deploy/make_dds_pki.sh's PKI,
# ENCRYPT governance), on loopback, a DDS domain of its own:
#  1. a secured lockstep run (plant, estimator, loop, and `mrac ctl` as the launcher, each
#     with its own identity) equals `mrac sim --config` of the same file, bit for bit, with
#     the default (encrypt) governance and with --protection sign; on the wire (a capture
#     of loopback, as root) the experiment's name is never in clear with encrypt, and is
#     with sign (the capture's control);
#  2. a participant without a certificate, one with a certificate of another CA, and one
#     with a valid certificate but permissions signed by another permissions CA (its own
#     Fast DDS lets it create a command writer: the remote side of access control) see no
#     loop and cannot start a run (the loop's run count and state unchanged); a recorder
#     without a certificate records nothing of a secured run;
#  3. a valid identity without a service's permissions (the recorder's, running
#     mrac-estimator) is refused at its first writer (θc itself: test_security.cpp);
#  4. an expired certificate, a certificate of a foreign CA, a tampered permissions
#     document and a missing file are configuration errors at start (exit 2) that name the
#     file and why.
# `security.sh wire` (Security.EncryptedOnTheWire) is step 1 alone with the capture, and
# only that: as root, a capture of loopback sees the experiment's name never in clear with
# encrypt and in clear with sign (the capture's control). Exit 77 (a skip, which ctest
# reports as one) when the capture cannot run here — not root, or no AF_PACKET.
# Exit 0 pass, 1 fail, 77 skip (wire mode only).
set -uo pipefail
MODE=${1:-all}
[[ $MODE == all || $MODE == wire ]] || { echo "usage: security.sh [wire]" >&2; exit 2; }
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${NANOMRAC_BIN_DIR:-$ROOT/build/bin}"
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-security.XXXXXX")"
# Two domains of the machine's registry (deploy/stack_lease.sh): its strangers are
# unsecured, and on a domain another stack used they would talk to that stack.
# shellcheck source=deploy/stack_lease.sh
. "$ROOT/deploy/stack_lease.sh"
# shellcheck source=tests/support/wait.sh
. "$ROOT/tests/support/wait.sh"
lease_domain NANOMRAC_DOMAIN || exit 1
lease_domain SIGN_DOMAIN || exit 1
export NANOMRAC_DDS_PROFILES="$ROOT/deploy/dds/profiles.xml"
unset NANOMRAC_DISCOVERY_SERVERS NANOMRAC_DDS_SECURITY
pids=()
cleanup() {
  # The stacks (mrac stack: their keepers stop their services, nothing left), then the rest by pid.
  stacks_down "$W"
  stop_pids "${pids[@]}"
  rm -rf "$W"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; for f in "$W"/*.log "$W"/*/logs/*.log; do [[ -f $f ]] && { echo "--- $f"; tail -n 4 "$f" | cut -c1-300; }; done; exit 1; }
as() {  # as IDENTITY CMD...: with that identity of the PKI in $W/pki ("": none)
  local id=$1; shift
  if [[ -n $id ]]; then NANOMRAC_DDS_SECURITY="$W/pki:$id" "$@"; else "$@"; fi
}
start() {  # start NAME IDENTITY CMD...: a program that is not the stack's (a stranger), its own pid in pids (exec), so cleanup stops it
  local name=$1 id=$2; shift 2
  (cd "$W" && NANOMRAC_DDS_SECURITY=${id:+$W/pki:$id} exec "$@" >"$W/$name.log" 2>&1 </dev/null) & pids+=($!)
}

"$ROOT/deploy/make_dds_pki.sh" "$W/pki" 2>/dev/null || fail "make_dds_pki.sh"
"$ROOT/deploy/make_dds_pki.sh" "$W/other" 2>/dev/null || fail "make_dds_pki.sh (the foreign PKI)"
cat >"$W/run.yaml" <<YAML
experiment: {name: payload-step, duration: 0.5, change_time: 0.25}
loop: {clock: lockstep, daq: dds, daq_timeout_ms: 10000}
YAML

echo "1. a secured lockstep run"
# On the wire (as root: a capture of loopback): the experiment's name, in the run's
# configuration and announcement, must not be readable with encrypt and must be with sign
# (signed, not encrypted: the control that the capture sees the run's data at all).
cap=""
if [[ $MODE == wire ]]; then
  [[ $(id -u) -eq 0 ]] || { echo "SKIP: the loopback capture needs root"; exit 77; }
  /usr/bin/python3 "$ROOT/tests/deploy/wire_capture.py" "$W/wire.json" payload-step "$NANOMRAC_DOMAIN" "$SIGN_DOMAIN" \
    2>"$W/wire.log" & cap=$!
  pids+=("$cap")
  # Until the capture says it is ready (its socket bound) or has died: an event, the 20 s a bound.
  _ready_or_dead() { [[ -f $W/wire.json.ready ]] || ! kill -0 "$cap" 2>/dev/null; }
  wait_until "the capture ready or ended" 20 _ready_or_dead || true  # judged just below, by the file
  # No AF_PACKET here (a sandbox without CAP_NET_RAW): a skip that says why, never a pass.
  [[ -f $W/wire.json.ready ]] || { echo "SKIP: the loopback capture could not start: $(tail -n 1 "$W/wire.log")"; exit 77; }
fi
# The stack, each service with its identity of $W/pki, up by the services' word (mrac stack
# up: with DDS Security, Fast DDS 2.9 rarely leaves a pair of participants that never start
# talking, docs/security.md; the launcher starts the side that is missing again).
"$BIN/mrac" stack up --dir "$W/stack" --domain "$NANOMRAC_DOMAIN" --dds-pki "$W/pki" --timeout 120 2>"$W/up.log" ||
  fail "the secured services are not up: $(cat "$W/up.log")"
"$BIN/mrac" sim --config "$W/run.yaml" --json --no-progress >"$W/offline.json" || fail "mrac sim"
as launcher "$BIN/mrac" ctl --issuer security-test --timeout 120 run --config "$W/run.yaml" --json >"$W/run.json" 2>"$W/ctl.log" ||
  fail "the secured run did not complete: $(tail -n 2 "$W/ctl.log")"
/usr/bin/python3 - "$W/run.json" "$W/offline.json" <<'PY' || fail "the secured run differs from the offline run"
import json, sys
run, off = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
assert run["end"] == "completed", run
assert run["samples"] == 20000, run["samples"]
assert run["tracking"]["rmse_um"] == off["tracking"]["rmse_um"], (run["tracking"], off["tracking"])
assert run["tracking"]["max_err_um"] == off["tracking"]["max_err_um"]
print("   completed, RMSE %.17g um = mrac sim; %d theta_c applied" % (run["tracking"]["rmse_um"], run["theta_c"]["applied"]))
PY
grep -q "bound to the run" "$W/stack/logs/loop.log" || fail "the secured loop never bound the estimator"
# The same with --protection sign (submessages signed, not encrypted), on a second domain.
"$ROOT/deploy/make_dds_pki.sh" "$W/pki-sign" --protection sign 2>/dev/null || fail "make_dds_pki.sh --protection sign"
grep -q "<metadata_protection_kind>SIGN<" "$W/pki-sign/governance.xml" || fail "the sign governance"
"$BIN/mrac" stack up --dir "$W/sign" --domain "$SIGN_DOMAIN" --dds-pki "$W/pki-sign" --timeout 120 2>"$W/up-sign.log" ||
  fail "the sign-mode services are not up: $(cat "$W/up-sign.log")"
NANOMRAC_DOMAIN=$SIGN_DOMAIN NANOMRAC_DDS_SECURITY="$W/pki-sign:launcher" "$BIN/mrac" ctl --issuer security-test --timeout 120 \
  run --config "$W/run.yaml" --json >"$W/run-sign.json" 2>"$W/ctl-sign.log" ||
  fail "the sign-mode run did not complete: $(tail -n 2 "$W/ctl-sign.log")"
"$BIN/mrac" stack down --dir "$W/sign" 2>"$W/down-sign.log" || fail "the sign-mode stack did not stop cleanly: $(cat "$W/down-sign.log")"
/usr/bin/python3 - "$W/run-sign.json" "$W/offline.json" <<'PY' || fail "the sign-mode run differs from the offline run"
import json, sys
run, off = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
assert run["end"] == "completed" and run["samples"] == 20000, run
assert run["tracking"]["rmse_um"] == off["tracking"]["rmse_um"], (run["tracking"], off["tracking"])
print("   with --protection sign: completed, RMSE = mrac sim")
PY
if [[ -n $cap ]]; then
  kill -TERM "$cap"
  wait "$cap" 2>/dev/null
  /usr/bin/python3 - "$W/wire.json" "$NANOMRAC_DOMAIN" "$SIGN_DOMAIN" <<'PY' || fail "on the wire (above)"
import json, sys
c = json.load(open(sys.argv[1]))
enc, sig = c[sys.argv[2]], c[sys.argv[3]]
print("   on the wire: encrypt %d packets, %d with 'payload-step' in clear; sign %d packets, %d with it"
      % (enc["packets"], enc["with_marker"], sig["packets"], sig["with_marker"]))
assert enc["packets"] > 10000 and sig["packets"] > 10000, "the capture missed the runs"
assert enc["with_marker"] == 0, "the encrypted run is readable on the wire"
assert sig["with_marker"] > 0, "the signed run's data never passed in clear: the capture sees nothing of it"
PY
  echo "PASS (on the wire)"
  exit 0
fi

echo "2. strangers see nothing and change nothing"
before=$(as launcher "$BIN/mrac" ctl --issuer security-test --timeout 10 status 2>"$W/st.log") || fail "the launcher sees no loop"
start snoop "" "$BIN/mrac-recorder" --dir "$W/snooped" --no-sync
snoop_pid=${pids[-1]}
wait_until "the recorder without a certificate up" 30 grep -q "mrac-recorder: domain .*, up" "$W/snoop.log" ||
  fail "the recorder without a certificate is not up within 30 s"
out=$("$BIN/mrac" ctl --issuer stranger --timeout 3 status 2>&1) && fail "a participant without a certificate saw the loop: $out"
echo "   without a certificate: $out"
NANOMRAC_DDS_SECURITY="$W/other:launcher" "$BIN/mrac" ctl --issuer foreigner --timeout 3 status >"$W/foreign.out" 2>&1 &&
  fail "a participant of another CA saw the loop: $(cat "$W/foreign.out")"
echo "   with another CA's certificate: $(tail -n 1 "$W/foreign.out")"
"$BIN/mrac" ctl --issuer stranger --timeout 3 run --config "$W/run.yaml" >"$W/stranger.out" 2>&1 &&
  fail "a participant without a certificate started a run"
# The remote side of access control: the recorder's own, valid certificate, with a
# permissions document it signed itself (another permissions CA) granting it commands. Its
# own Fast DDS accepts that document, so it creates the command writer; only the secured
# services' check of the document it sends in the handshake (against the deployment's
# permissions CA) keeps it out.
mkdir -p "$W/forged/recorder"
cp "$W/pki/identity_ca.pem" "$W/other/permissions_ca.pem" "$W/forged/"
cp "$W/pki/recorder/cert.pem" "$W/pki/recorder/key.pem" "$W/forged/recorder/"
forge() { openssl smime -sign -in "$1" -text -out "$2" -signer "$W/other/permissions_ca.pem" -inkey "$W/other/private/permissions_ca.key"; }
forge "$W/pki/governance.xml" "$W/forged/governance.p7s"
sed 's|CN=launcher,O=nanomrac|CN=recorder,O=nanomrac|; s|nanomrac_launcher|nanomrac_recorder|' \
  "$W/pki/launcher/permissions.xml" >"$W/forged/recorder/permissions.xml"
grep -q "<subject_name>CN=recorder,O=nanomrac</subject_name>" "$W/forged/recorder/permissions.xml" || fail "forging the permissions"
forge "$W/forged/recorder/permissions.xml" "$W/forged/recorder/permissions.p7s"
NANOMRAC_DDS_SECURITY="$W/forged:recorder" "$BIN/mrac" ctl --issuer forger --timeout 3 status >"$W/forged.out" 2>&1
rc=$?
((rc == 5)) && grep -q "no mrac-loop status" "$W/forged.out" ||
  fail "the recorder with self-signed permissions: exit $rc (5: no loop seen), $(tail -n 1 "$W/forged.out")"
NANOMRAC_DDS_SECURITY="$W/forged:recorder" "$BIN/mrac" ctl --issuer forger --timeout 3 run --config "$W/run.yaml" \
  >"$W/forged-run.out" 2>&1
rc=$?
((rc == 5)) && grep -q "fewer than 3 services answer" "$W/forged-run.out" ||
  fail "the recorder with self-signed permissions starting a run: exit $rc, $(tail -n 1 "$W/forged-run.out")"
echo "   the recorder's certificate with permissions of another CA: its writers are created, no service matches them"
as launcher "$BIN/mrac" ctl --issuer security-test --timeout 120 run --config "$W/run.yaml" --json >"$W/run2.json" 2>"$W/ctl2.log" ||
  fail "the second secured run did not complete"
after=$(as launcher "$BIN/mrac" ctl --issuer security-test --timeout 10 status 2>>"$W/st.log") || fail "the launcher lost the loop"
/usr/bin/python3 - "$before" "$after" "$W/run2.json" <<'PY' || fail "the strangers changed something"
import json, sys
b, a, run2 = json.loads(sys.argv[1]), json.loads(sys.argv[2]), json.load(open(sys.argv[3]))
assert b["state"] == a["state"] == "inactive", (b, a)
assert a["run_id"] == run2["run_id"], (a, run2["run_id"])  # the only run since: the launcher's
print("   the loop: %s before and after; the only run since is the launcher's (%d)" % (a["state"], a["run_id"]))
PY
# The snooping recorder stopped after the run, by its own account: it opened no file (it
# opens a run's file at the run's first message it gets).
kill -TERM "$snoop_pid"
wait "$snoop_pid" 2>/dev/null || true
grep -q "mrac-recorder: stopped; 0 file(s)" "$W/snoop.log" ||
  fail "the recorder without a certificate did not stop saying it wrote no file: $(tail -n 2 "$W/snoop.log")"
n=$(find "$W/snooped" -name '*.mcap' 2>/dev/null | wc -l)
((n == 0)) || fail "a recorder without a certificate recorded $n files of secured runs"
echo "   a recorder without a certificate recorded nothing of the secured run"

echo "3. a valid identity without the permissions of a service"
as recorder timeout 20 "$BIN/mrac-estimator" >"$W/wrongid.log" 2>&1
rc=$?
grep -q "cannot create a writer on 'nanomrac/" "$W/wrongid.log" && ((rc == 1)) ||
  fail "mrac-estimator with the recorder's identity: exit $rc, $(tail -n 1 "$W/wrongid.log")"
echo "   mrac-estimator as the recorder: refused, $(grep -o "cannot create a writer on '[^']*'" "$W/wrongid.log" | head -1)"
echo "   (theta_c itself: Security.TheRecordersIdentityReadsThetaCButCannotPublishIt)"

echo "4. bad files are refused at start, by name"
refused() {  # refused WHAT EXPECTED-TEXT: mrac-loop with $W/bad:loop exits 2 naming it
  NANOMRAC_DDS_SECURITY="$W/bad:loop" timeout 20 "$BIN/mrac-loop" >"$W/bad.log" 2>&1
  local rc=$?
  ((rc == 2)) && grep -q "$2" "$W/bad.log" || fail "$1: exit $rc, $(tail -n 1 "$W/bad.log")"
  echo "   $1: $(grep -o "dds.security: .*" "$W/bad.log" | head -1)"
}
fresh() { rm -rf "$W/bad"; cp -a "$W/pki" "$W/bad"; }
# An expired certificate, issued by the identity CA (openssl ca with past dates).
fresh
mkdir -p "$W/ca"
: >"$W/ca/index.txt"
echo 1000 >"$W/ca/serial"
cat >"$W/ca/ca.cnf" <<CNF
[ca]
default_ca = ca
[ca]
database = $W/ca/index.txt
new_certs_dir = $W/ca
serial = $W/ca/serial
default_md = sha256
policy = any
[any]
commonName = supplied
CNF
openssl req -new -key "$W/bad/loop/key.pem" -subj "/O=nanomrac/CN=loop" -out "$W/ca/loop.csr" 2>/dev/null
openssl ca -batch -config "$W/ca/ca.cnf" -cert "$W/pki/identity_ca.pem" -keyfile "$W/pki/private/identity_ca.key" \
  -startdate 20200101000000Z -enddate 20210101000000Z -in "$W/ca/loop.csr" -out "$W/bad/loop/cert.pem" -notext 2>"$W/ca.log" ||
  fail "openssl ca: $(tail -n 2 "$W/ca.log")"
refused "expired certificate" "has expired"
fresh
cp "$W/other/loop/cert.pem" "$W/other/loop/key.pem" "$W/bad/loop/"
refused "another CA's certificate" "is not issued by the identity CA"
fresh
sed -i 's|nanomrac/theta_c|nanomrac/theta_x|' "$W/bad/loop/permissions.p7s"
refused "tampered permissions" "changed after signing"
fresh
rm "$W/bad/governance.p7s"
refused "missing governance" "governance '.*' is missing"
echo "PASS"
