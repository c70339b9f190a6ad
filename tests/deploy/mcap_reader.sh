#!/usr/bin/env bash
# Recording.AStandardMcapReaderReadsTheRun: a recording of mrac-recorder read by a reader that
# is not nanomrac's (tests/support/mcap_reader/read.cjs: Foxglove's @mcap/core, the file's
# own omgidl schemas parsed by Foxglove's OMG IDL parser, CDR decoded by its reader; pinned
# by package-lock.json, installed by the README's test command into BUILD/npm/mcap_reader).
# A stack of `mrac stack` (estimator, loop on its in-process twin, recorder) records a 0.5 s
# freerun run; then:
#   1. the reader opens the file through its summary and indexes (CRCs checked), every
#      channel with the omgidl schema of its type and cdr messages, the same message count
#      per channel as `mrac record info`;
#   2. the sample blocks it decodes with the file's schema give every sample of the run, y and
#      u equal to `mrac record export --csv` (nanomrac's own decoder), bit for bit.
# Exit 0 pass, 1 fail.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BIN="${NANOMRAC_BIN_DIR:-$ROOT/build/bin}"
NPM_DIR="${NANOMRAC_NPM_DIR:-$(dirname "$BIN")/npm}/mcap_reader"
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-mcapreader.XXXXXX")"
# shellcheck source=deploy/stack_lease.sh
. "$ROOT/deploy/stack_lease.sh"
lease_domain D || exit 1
export NANOMRAC_DDS_PROFILES="$ROOT/deploy/dds/profiles.xml"
unset NANOMRAC_DDS_SECURITY NANOMRAC_DISCOVERY_SERVERS
cleanup() {
  stacks_down "$W"
  rm -rf "$W"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; for f in "$W"/s/logs/*.log; do [[ -f $f ]] && { echo "--- $f"; tail -n 5 "$f" | cut -c1-300; }; done; exit 1; }

command -v node >/dev/null || fail "no node: the README's test command (deploy/nanomrac.sh test) installs nodejs"
[[ -d $NPM_DIR/node_modules/@mcap/core ]] ||
  fail "no $NPM_DIR/node_modules: the README's test command (deploy/nanomrac.sh test) installs the pinned packages"
cat >"$W/run.yaml" <<YAML
experiment: {name: stationary-1, duration: 0.5}
loop: {clock: freerun, daq: twin}
YAML
"$BIN/mrac" stack up --dir "$W/s" --domain "$D" --config "$W/run.yaml" --services estimator,loop,recorder --timeout 120 \
  >/dev/null 2>"$W/up.log" || fail "the stack did not come up: $(cat "$W/up.log")"
"$BIN/mrac" ctl --domain "$D" --issuer mcap-reader --timeout 120 run --config "$W/run.yaml" --json >"$W/run.json" \
  2>"$W/ctl.log" || fail "the run failed: $(tail -n 3 "$W/ctl.log")"
# The run's file is complete once the recorder closed it (after its linger): `mrac stack
# down` stops the recorder, which closes every file it has open first.
"$BIN/mrac" stack down --dir "$W/s" >/dev/null 2>&1 || fail "mrac stack down: something was left"
files=("$W"/s/recordings/run-*.mcap)
[[ -f ${files[0]} ]] || fail "no run recording in $W/s/recordings"
F="${files[0]}"
echo "1. $F read by @mcap/core with its own schemas"
NODE_PATH="$NPM_DIR/node_modules" node "$ROOT/tests/support/mcap_reader/read.cjs" "$F" >"$W/standard.json" 2>"$W/node.log" ||
  fail "the standard reader could not read the file: $(cat "$W/node.log")"
"$BIN/mrac" record info "$F" --json >"$W/info.json" 2>"$W/info.log" || fail "mrac record info: $(cat "$W/info.log")"
"$BIN/mrac" record export "$F" --topic nanomrac/samples --csv -o "$W/samples.csv" >/dev/null 2>"$W/export.log" ||
  fail "mrac record export: $(cat "$W/export.log")"
/usr/bin/python3 - "$W/standard.json" "$W/info.json" "$W/samples.csv" "$W/run.json" <<'PY' || exit 1
import csv, json, struct, sys
std, info, rows, run = json.load(open(sys.argv[1])), json.load(open(sys.argv[2])), list(csv.DictReader(open(sys.argv[3]))), json.load(open(sys.argv[4]))
bad = []
ours = {c["topic"]: c for c in info["channels"]}
if set(ours) != set(std["channels"]):
    bad.append(f"channels: nanomrac {sorted(ours)}, the standard reader {sorted(std['channels'])}")
for topic, c in std["channels"].items():
    if c["schema_encoding"] != "omgidl" or c["message_encoding"] != "cdr":
        bad.append(f"{topic}: schema encoding {c['schema_encoding']}, message encoding {c['message_encoding']}")
    if topic in ours and ours[topic]["messages"] != c["count"]:
        bad.append(f"{topic}: {c['count']} messages read, mrac record info says {ours[topic]['messages']}")
print(f"   {len(std['channels'])} channels, {sum(c['count'] for c in std['channels'].values())} messages, "
      f"every schema omgidl, every message cdr, counts as mrac record info's")
bits = lambda x: struct.pack("<d", float(x)).hex()
theirs = {k: (y, u) for k, y, u in std["samples"]}
n = run["samples"]
print(f"2. {len(theirs)} samples decoded with the file's schema (the run: {n}), against mrac record export's {len(rows)}")
if len(theirs) != n or len(rows) != n:
    bad.append(f"samples: the standard reader {len(theirs)}, mrac record export {len(rows)}, the run {n}")
differ = 0
for r in rows:
    k = int(r["k"])
    t = theirs.get(k)
    if t is None or t[0] != bits(r["y"]) or t[1] != bits(r["u"]):
        differ += 1
if differ:
    bad.append(f"{differ} samples whose y or u differ between the two readers")
for b in bad:
    print("FAIL:", b)
if bad:
    sys.exit(1)
print("   y and u of every sample equal, bit for bit")
PY
echo "PASS"
