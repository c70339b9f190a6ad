#!/usr/bin/env bash
# Starts the nanomrac daemons as local processes on loopback with a private DDS domain
# (mrac-plant, mrac-estimator, mrac-loop, mrac-recorder), runs the experiment of the YAML file through
# them (configure + start run, waiting for the run's end: `mrac ctl run`), prints the
# tracking and estimate summary next to the offline run of the same file, makes the
# report (Fig. 10 / 11, tracking table) from the run's recording, and stops everything
# cleanly, also on Ctrl-C.
#
#   deploy/launch.sh [config.yaml]      default: deploy/configs/payload_step.yaml
# Environment: BUILD_DIR (default build), OUT_DIR (default out/services),
#              NANOMRAC_DOMAIN (default: one leased from the machine's registry; `mrac stack`
#              holds it), the services' logs in OUT_DIR/stack/logs,
#              RECORD_DIR (default OUT_DIR/recordings; RECORD=0: no recorder),
#              the DDS domain is closed (docs/security.md): DDS Security with the PKI in
#              OUT_DIR/dds-pki (made on first use, kept), each service and `mrac ctl` (the
#              launcher) with its identity; DDS_SECURITY=0: an open domain, loopback only;
#              RT_CPU (unset: none; N: the loop's RT thread alone on CPU N, the rest on the others).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
OUT="${OUT_DIR:-$ROOT/out/services}"
CONFIG="${1:-$ROOT/deploy/configs/payload_step.yaml}"
export NANOMRAC_DDS_PROFILES="${NANOMRAC_DDS_PROFILES:-$ROOT/deploy/dds/profiles.xml}"
mkdir -p "$OUT"
[[ -f "$CONFIG" ]] || { echo "launch: no such config: $CONFIG" >&2; exit 2; }
RECORD_DIR="${RECORD_DIR:-$OUT/recordings}"
for b in mrac-plant mrac-estimator mrac-loop mrac-recorder mrac; do
  [[ -x "$BIN/$b" ]] || { echo "launch: $BIN/$b missing: build first (deploy/nanomrac.sh main)" >&2; exit 2; }
done

SECURE=1
case "${DDS_SECURITY:-1}" in 1) ;; 0) SECURE=0 ;;
  *) echo "launch: DDS_SECURITY='${DDS_SECURITY}' (allowed: 1 closed domain, the default; 0 open, loopback only)" >&2; exit 2 ;; esac
if ((SECURE)); then
  "$ROOT/deploy/make_dds_pki.sh" "$OUT/dds-pki" 2>/dev/null
else
  echo "[launch] WARNING: DDS_SECURITY=0: the DDS domain is OPEN: any process on this host can read" \
    "every topic and command the services; bound to loopback (127.0.0.1) only (docs/security.md)" >&2
fi

# The services as one stack (mrac stack: a keeper holds the domain, starts, reaps and stops
# them, and checks that nothing is left): up, the run, down — also on Ctrl-C.
STACK="$OUT/stack"
services=plant,estimator$([[ "${RECORD:-1}" != 0 ]] && echo ",recorder"),loop
down() { [[ -f $STACK/keeper.pid ]] && "$BIN/mrac" stack down --dir "$STACK" 2>>"$OUT/ctl.log" || true; }
trap down EXIT
trap 'echo "launch: interrupted, stopping the services" >&2; exit 130' INT TERM
: >"$OUT/ctl.log"
"$BIN/mrac" stack up --dir "$STACK" --services "$services" --config "$CONFIG" --recordings "$RECORD_DIR" \
  ${NANOMRAC_DOMAIN:+--domain "$NANOMRAC_DOMAIN"} $( ((SECURE)) && echo "--dds-pki $OUT/dds-pki") \
  ${RT_CPU:+--rt-cpu "$RT_CPU"} --timeout 120 \
  2>>"$OUT/ctl.log" || { echo "launch: the services did not come up:" >&2; cat "$OUT/ctl.log" >&2; exit 5; }
domain=$(sed -n 's/^export NANOMRAC_DOMAIN=//p' "$STACK/env")
echo "[launch] domain $domain$( ((SECURE)) && echo " (DDS Security)" || echo " (OPEN, loopback only)"), config $CONFIG, logs in $STACK/logs" >&2
set +e
# The run through the launcher's identity (the stack's env has the shell's).
NANOMRAC_DOMAIN=$domain NANOMRAC_DDS_SECURITY=$( ((SECURE)) && echo "$OUT/dds-pki:launcher") "$BIN/mrac" ctl --issuer launch --timeout 30 run --config "$CONFIG" \
  --json >"$OUT/loop.json" 2>>"$OUT/ctl.log"
rc=$?
set -e
down
if [[ $rc -ne 0 && $rc -ne 3 ]]; then
  echo "launch: the run did not complete (mrac ctl exit $rc):" >&2
  cat "$OUT/ctl.log" >&2
  tail -n 5 "$STACK/logs/loop.log" >&2
  exit "$rc"
fi
"$BIN/mrac" sim --config "$CONFIG" --json --no-progress >"$OUT/offline.json"

/usr/bin/python3 - "$OUT" <<'PY' || { cat "$OUT/loop.json"; tail -n 2 "$STACK/logs/estimator.log"; }
import json, sys, re
out = sys.argv[1]
loop = json.load(open(out + "/loop.json"))
off = json.load(open(out + "/offline.json"))
est = open(out + "/stack/logs/estimator.log").read()
m = re.findall(r"estimate b0 ([-0-9.e+]+), a1 ([-0-9.e+]+), a0 ([-0-9.e+]+)", est)
t = loop["tracking"]
print("[launch] through the services: run %d, %d samples, %s; RMSE over the %s %.4f um (%.2f %%), max %.4f um"
      % (loop["run_id"], loop["samples"], loop["end"], t["window"], t["rmse_um"], 100 * t["rmse_rel"], t["max_err_um"]))
if m:
    print("[launch] estimator's final estimate: b0 %s, a1 %s, a0 %s" % m[-1])
f = off["estimates"]["final"]
o = off["tracking"]
print("[launch] offline (mrac sim --config):  RMSE %.4f um (%.2f %%); estimate b0 %.6g, a1 %.6g, a0 %.6g"
      % (o["rmse_um"], 100 * o["rmse_rel"], f["b0"], f["a1"], f["a0"]))
print("[launch] theta_c in force %d, refused %d, estimator losses %d; ring drops %d; compute p50/p99/max %.1f/%.1f/%.0f us"
      % (loop["theta_c"]["sequence_in_force"], loop["theta_c"]["refusals"], loop["theta_c"]["estimator_losses"],
         loop["data_plane"]["ring_drops"], loop["compute_us"]["p50"], loop["compute_us"]["p99"], loop["compute_us"]["max"]))
PY
if [[ "${RECORD:-1}" != 0 ]]; then
  # The run's file: named by its run id; the newest of that id.
  run_id=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["run_id"])' "$OUT/loop.json")
  rec=$(ls -t "$RECORD_DIR"/run-$(printf '%06d' "$run_id")-*.mcap 2>/dev/null | head -n 1 || true)
  if [[ -n "$rec" ]]; then
    echo "[launch] recording: $rec"
    "$BIN/mrac" report "$rec" --plot "$OUT/recorded" | sed 's/^/[launch] /'
  else
    echo "launch: no recording of run $run_id in $RECORD_DIR (see $STACK/logs/recorder.log)" >&2
    rc=1
  fi
fi
exit $rc
