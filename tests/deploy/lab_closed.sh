#!/usr/bin/env bash
# Lab.ClosedByDefault: deploy/lab.sh as the README runs it (no DDS_SECURITY given).
#  1. the DDS domain is secured: a participant without the lab's certificates, and one with
#     another CA's, reads no status and its abort goes unanswered and changes nothing (the
#     gateway still reports the loop inactive, no fault); the lab shell's identity (out/lab/env)
#     reads the loop's status but cannot send a command;
#  2. the PKI is made on first use and kept (the same CA across `up`s), its CA keys readable
#     by root only;
#  3. one stack per LAB_DIR: a second `up` is refused while the first runs, two `up`s at
#     once leave exactly one stack, `down` stops everything and removes env;
#  4. DDS_SECURITY=0: an open domain, with a warning, every unicast socket of the stack on
#     127.0.0.1 (ss -lunp), multicast discovery joined on loopback only.
# Exit 0 pass, 1 fail.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${NANOMRAC_BIN_DIR:-$ROOT/build/bin}"
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-labclosed.XXXXXX")"
# A domain of the machine's registry (deploy/stack_lease.sh), held while this script runs.
# shellcheck source=deploy/stack_lease.sh
. "$ROOT/deploy/stack_lease.sh"
lease_domain NANOMRAC_DOMAIN || exit 1
unset NANOMRAC_DDS_SECURITY NANOMRAC_DISCOVERY_SERVERS DDS_SECURITY NANOMRAC_DDS_OPEN
export BUILD_DIR="$(dirname "$BIN")" NANOMRAC_LAB_PORT=0
LAB1="$W/lab1" LAB2="$W/lab2"
cleanup() {
  LAB_DIR="$LAB1" "$ROOT/deploy/lab.sh" down >/dev/null 2>&1
  LAB_DIR="$LAB2" DDS_SECURITY=0 "$ROOT/deploy/lab.sh" down >/dev/null 2>&1
  rm -rf "$W"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; for f in "$W"/*/logs/*.log "$W"/*.log; do [[ -f $f ]] && { echo "--- $f"; tail -n 5 "$f" | cut -c1-300; }; done; exit 1; }
ctl() { "$BIN/mrac" ctl --timeout "$@"; }

echo "1. deploy/lab.sh up, as the README runs it: a closed domain"
LAB_DIR="$LAB1" "$ROOT/deploy/lab.sh" up 2>"$W/up1.log" || fail "lab.sh up failed: $(cat "$W/up1.log")"
grep -q "DDS Security" "$W/up1.log" || fail "lab.sh up did not say the domain is secured: $(cat "$W/up1.log")"
# shellcheck disable=SC1091
. "$LAB1/env"
[[ $NANOMRAC_DDS_SECURITY == "$LAB1/dds-pki:shell" ]] || fail "the lab shell's identity is '$NANOMRAC_DDS_SECURITY', not shell"
ctl 20 status >"$W/shell_status.json" 2>"$W/shell_status.log" || fail "the lab shell cannot read the loop's status"
grep -q '"state"' "$W/shell_status.json" || fail "no state in the shell's status"
ctl 5 abort >/dev/null 2>"$W/shell_abort.log" && fail "the lab shell's identity sent an abort"
# Strangers: no certificate, and another CA's (a PKI of its own, its launcher may command).
"$ROOT/deploy/make_dds_pki.sh" "$W/other-pki" 2>/dev/null
for who in none other; do
  if [[ $who == none ]]; then sec=""; else sec="$W/other-pki:launcher"; fi
  NANOMRAC_DDS_SECURITY="$sec" ctl 4 status >/dev/null 2>"$W/stranger_$who.log"
  rc=$?
  [[ $rc -eq 5 ]] || fail "a participant with $who certificates read the loop's status (exit $rc)"
  NANOMRAC_DDS_SECURITY="$sec" ctl 4 abort >/dev/null 2>>"$W/stranger_$who.log"
  rc=$?
  [[ $rc -ne 0 ]] || fail "a participant with $who certificates got its abort answered"
done
"$BIN/mrac" lab status --json >"$W/after.json" 2>&1 || fail "mrac lab status failed: $(cat "$W/after.json")"
/usr/bin/python3 - "$W/after.json" <<'PY' || fail "the strangers changed the stage: $(cat "$W/after.json")"
import json, sys
s = json.load(open(sys.argv[1]))
assert str(s.get("state", "")).endswith("INACTIVE"), s.get("state")
assert not s.get("run_active", s.get("runActive")), s
PY

echo "2. the PKI is kept across ups; its CA keys are root's only"
ca1=$(sha256sum "$LAB1/dds-pki/identity_ca.pem" | cut -d' ' -f1)
[[ $(stat -c %a "$LAB1/dds-pki/private") == 700 ]] || fail "dds-pki/private is mode $(stat -c %a "$LAB1/dds-pki/private")"
for k in "$LAB1"/dds-pki/private/*.key; do
  [[ $(stat -c %a "$k") == 600 ]] || fail "$k is mode $(stat -c %a "$k")"
done

echo "3. one stack per LAB_DIR"
LAB_DIR="$LAB1" "$ROOT/deploy/lab.sh" up 2>"$W/up1b.log" && fail "a second up on a LAB_DIR in use succeeded"
grep -q "already up\|in use" "$W/up1b.log" || fail "the second up did not say why: $(cat "$W/up1b.log")"
LAB_DIR="$LAB1" "$ROOT/deploy/lab.sh" down 2>/dev/null || fail "down failed"
[[ ! -f $LAB1/env ]] || fail "down left $LAB1/env"
LAB_DIR="$LAB1" "$ROOT/deploy/lab.sh" up 2>/dev/null || fail "up after down failed"
[[ $(sha256sum "$LAB1/dds-pki/identity_ca.pem" | cut -d' ' -f1) == "$ca1" ]] || fail "the PKI was made anew"
LAB_DIR="$LAB1" "$ROOT/deploy/lab.sh" down 2>/dev/null
rm -rf "$W/race"
LAB_DIR="$W/race" "$ROOT/deploy/lab.sh" up >"$W/race_a.log" 2>&1 & a=$!
LAB_DIR="$W/race" "$ROOT/deploy/lab.sh" up >"$W/race_b.log" 2>&1 & b=$!
wait $a; ra=$?
wait $b; rb=$?
(( (ra == 0) + (rb == 0) == 1 )) ||
  fail "two ups at once: exits $ra and $rb (want exactly one 0); first: $(tail -n 4 "$W/race_a.log"); second: $(tail -n 4 "$W/race_b.log")"
pids=$(cat "$W/race/pids")
LAB_DIR="$W/race" "$ROOT/deploy/lab.sh" down 2>/dev/null
for p in $pids; do kill -0 "$p" 2>/dev/null && fail "down left pid $p running"; done
for p in $(pgrep -f "$W/race" || true); do fail "a process of the race's stack is still running: $(ps -o args= -p "$p")"; done

echo "4. DDS_SECURITY=0: open, said so, and on loopback only"
LAB_DIR="$LAB2" DDS_SECURITY=0 "$ROOT/deploy/lab.sh" up 2>"$W/up2.log" || fail "the open lab did not come up"
grep -q "OPEN" "$W/up2.log" || fail "no warning that the domain is open: $(cat "$W/up2.log")"
grep -q "is OPEN" "$LAB2/logs/loop.log" || fail "the loop's log does not say its domain is open"
# The stack's pids are the daemons (each its own crash supervisor) and the services they run
# (their children: they own the sockets).
pids2=$(for p in $(cat "$LAB2/pids"); do echo "$p"; pgrep -P "$p"; done | tr '\n' ',' | sed 's/,$//')
ss -H -lunp >"$W/ss.txt"
/usr/bin/python3 - "$W/ss.txt" "$pids2" "$NANOMRAC_DOMAIN" <<'PY' || fail "a socket of the open stack listens beyond loopback: $(cat "$W/bad.txt" 2>/dev/null)"
import re, sys
lines = open(sys.argv[1]).read().splitlines()
pids = set(sys.argv[2].split(","))
domain = int(sys.argv[3])
multicast = {7400 + 250 * domain, 7401 + 250 * domain}  # RTPS well-known multicast ports of the domain
bad, seen = [], 0
for l in lines:
    owners = set(re.findall(r"pid=(\d+)", l))
    if not owners & pids:
        continue
    seen += 1
    local = l.split()[3]
    addr, port = local.rsplit(":", 1)
    if addr in ("127.0.0.1",):
        continue
    if addr in ("0.0.0.0", "*", "239.255.0.1") and int(port) in multicast:
        continue  # multicast reception (bound to the RTPS group), joined on lo only (interfaceWhiteList)
    bad.append(l)
open(sys.argv[1].replace("ss.txt", "bad.txt"), "w").write("\n".join(bad))
print("open stack: %d UDP sockets, %d beyond loopback" % (seen, len(bad)))
assert seen > 0 and not bad
PY
LAB_DIR="$LAB2" DDS_SECURITY=0 "$ROOT/deploy/lab.sh" down 2>/dev/null
echo "PASS"
