#!/usr/bin/env bash
# nanomrac quick start: one script, two commands (see README.md).
#
#   deploy/nanomrac.sh main   install what is missing, build, run the main job
#   deploy/nanomrac.sh test   install what is missing, build, run the whole test suite
#   deploy/nanomrac.sh build  install what is missing, build (deploy/docker/Dockerfile uses it)
#   deploy/nanomrac.sh compose  install, build, the stack in Docker: up, the experiment
#                             through the gateway, the result, down (deploy/compose.sh demo)
#
# Idempotent: packages already installed are not touched (apt-get update runs only when
# something is missing), the build tree is configured once and rebuilt incrementally.
# Environment: BUILD_DIR (default build), OUT_DIR (default out), JOBS (build jobs, default 2),
# TEST_JOBS (tests run at once, default 4: most of an integration test's time is waiting on
# its services, each test has its own DDS domains and ports; tests/CMakeLists.txt),
# NANOMRAC_TARGETS (build only these CMake targets, space-separated).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD_DIR="${BUILD_DIR:-$ROOT/build}"
OUT_DIR="${OUT_DIR:-$ROOT/out}"
JOBS="${JOBS:-2}"
TEST_JOBS="${TEST_JOBS:-4}"

# Debian 12 packages: toolchain, the stack the design card names (Fast DDS + fastddsgen,
# Eigen, spdlog, gRPC + protobuf), the CLI's libraries, test and benchmark frameworks,
# gnuplot for the PNG plots, python3 for the launcher's summary and the validation
# runner, openssl for the gateway's certificates and token hashes, and Debian's
# python3-grpcio/protobuf/numpy/matplotlib for the Python lab client and its tests, and
# libzstd/liblz4 for the recordings' chunk compression (MCAP), and fastdds-tools (the
# discovery server) with iproute2 and nftables for the multi-host test across network
# namespaces, and websocketpp with standalone asio for the gateway's web panel (HTTPS and WebSockets).
PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config
  libeigen3-dev libspdlog-dev libfmt-dev
  libfastrtps-dev libfastcdr-dev fastddsgen
  libgrpc++-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc
  libyaml-cpp-dev nlohmann-json3-dev libcli11-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  gnuplot-nox python3
  openssl libssl-dev python3-grpcio python3-protobuf python3-numpy python3-matplotlib
  libzstd-dev liblz4-dev
  fastdds-tools iproute2 nftables
  libwebsocketpp-dev libasio-dev
)
# The test suite's own (`test` only, not the images' builds): Node.js and npm (Debian's,
# unless an npm is there already: a Node.js distribution's own) for the pinned JavaScript
# packages of the tests (tests/support/mcap_reader: a standard MCAP reader; web_panel:
# puppeteer-core), Debian's Chromium, the browser the web panel's test opens it in, and zsh,
# which the CLI's completion test loads `mrac completion zsh` in, and pandas, the Python client's
# DataFrames (optional for a user: the arrays need only numpy).
TEST_PACKAGES=(nodejs chromium zsh python3-pandas)
command -v npm >/dev/null || TEST_PACKAGES+=(npm)
# The container deployment (deploy/compose.sh, the compose test): Debian's Docker engine,
# docker-compose 1.29 and debootstrap for the local base image (no Docker Hub needed).
DEPLOY_PACKAGES=(docker.io docker-compose debootstrap)

log() { printf '[nanomrac] %s\n' "$*" >&2; }

install_missing() {
  local missing=() want=("${PACKAGES[@]}")
  ((${NO_DEPLOY_PACKAGES:-0})) || want+=("${DEPLOY_PACKAGES[@]}")
  [[ ${1:-} == test ]] && want+=("${TEST_PACKAGES[@]}")
  for p in "${want[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if ((${#missing[@]} == 0)); then
    log "all ${#want[@]} Debian packages present"
    return
  fi
  log "installing: ${missing[*]}"
  local sudo=()
  if [[ $(id -u) -ne 0 ]]; then
    command -v sudo >/dev/null || { log "error: not root and no sudo; install: ${missing[*]}"; exit 1; }
    sudo=(sudo)
  fi
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
}

build() {
  if [[ ! -f "$BUILD_DIR/CMakeCache.txt" ]]; then
    log "configuring $BUILD_DIR"
    cmake -S "$ROOT" -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release
  fi
  local targets=()
  # NANOMRAC_TARGETS: only these (deploy/docker/Dockerfile builds the six programs).
  [[ -n ${NANOMRAC_TARGETS:-} ]] && read -r -a targets <<<"--target $NANOMRAC_TARGETS"
  log "building (-j$JOBS)${NANOMRAC_TARGETS:+: $NANOMRAC_TARGETS}"
  cmake --build "$BUILD_DIR" -j "$JOBS" "${targets[@]}"
}

# The pinned JavaScript packages the suite needs (package-lock.json: exact versions and
# hashes), installed with `npm ci` into $BUILD_DIR/npm/NAME — never inside a test, and again
# only when the lock file changed (a second run is offline and fast).
npm_packages() {
  local name src dst
  for src in "$ROOT"/tests/support/*/package-lock.json; do
    [[ -f $src ]] || continue
    name="$(basename "$(dirname "$src")")"
    dst="$BUILD_DIR/npm/$name"
    if [[ -f $dst/node_modules/.package-lock.json ]] && cmp -s "$src" "$dst/package-lock.json"; then
      log "npm packages of $name present"
      continue
    fi
    log "npm ci: $name ($(dirname "$src"))"
    mkdir -p "$dst"
    cp "$(dirname "$src")/package.json" "$src" "$dst/"
    (cd "$dst" && npm ci --ignore-scripts --no-audit --no-fund --loglevel=error)
  done
}

# The web panel in Debian's Chromium (tests/support/web_panel/panel_check.cjs, puppeteer-core
# from the pinned packages): MODE (shot | scan-shot) FILE.png K — logged in as the viewer, it
# says so in $OUT_DIR/lab/panel.ready, then waits for the run's data past sample K (the scan's
# frame to have K lines) and keeps the screenshot.
panel_shot() {
  local mode=$1 png=$2 k=$3
  rm -f "$OUT_DIR/lab/panel.ready"
  (. "$OUT_DIR/lab/env" && NANOMRAC_WEB_TOKEN="$(cat "$NANOMRAC_VIEWER_TOKEN_FILE")" NODE_PATH="$BUILD_DIR/npm/web_panel/node_modules" \
     node "$ROOT/tests/support/web_panel/panel_check.cjs" "$mode" "${NANOMRAC_WEB_URL%/}" - "${png%.png}.json" "$png" "$k" "$OUT_DIR/lab/panel.ready")
  /usr/bin/python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); sys.exit("the panel: " + r["error"] if "error" in r else 0)' "${png%.png}.json"
}
panel_ready() {
  for _ in $(seq 600); do [[ -f $OUT_DIR/lab/panel.ready ]] && return 0; sleep 0.1; done
  log "the web panel did not open within 60 s"
  return 1
}

main_job() {
  mkdir -p "$OUT_DIR"
  local mrac="$BUILD_DIR/bin/mrac"
  log "main job: the paper's design (Table I case 1, Table II) -> $OUT_DIR"
  "$mrac" design --bode "$OUT_DIR/design_bode.csv" --plot "$OUT_DIR/design_fig7.png"
  "$mrac" design --json >"$OUT_DIR/design.json"
  "$mrac" design --b0 2.33e6 --a1 131 --a0 21.9e6 --json >"$OUT_DIR/design_no_payload.json"
  log "grid search of Section IV-A"
  "$mrac" design --grid | tee "$OUT_DIR/design_grid.txt" | tail -n 1
  log "the payload-change experiment of Fig. 10 on the digital twin (paper's scheme)"
  "$mrac" sim --experiment payload-step --plot "$OUT_DIR/payload_step"
  "$mrac" sim --experiment payload-step --json --no-progress >"$OUT_DIR/payload_step.json"
  log "the same with nanomrac's harmonic feedforward"
  "$mrac" sim --experiment payload-step --harmonics 8 --no-progress | tail -n 2
  "$mrac" sim --experiment payload-step --harmonics 8 --json --no-progress >"$OUT_DIR/payload_step_hff.json"
  log "the same experiment through the services: mrac-plant + mrac-estimator + mrac-loop (lockstep, DDS), recorded by mrac-recorder (MCAP), reported from the recording"
  OUT_DIR="$OUT_DIR/services" BUILD_DIR="$BUILD_DIR" "$ROOT/deploy/launch.sh" "$ROOT/deploy/configs/payload_step.yaml"
  log "the same experiment remotely: deploy/lab.sh up, the Python client through mrac-gateway (TLS, token, lease), Fig. 10 from the streamed estimates"
  LAB_DIR="$OUT_DIR/lab" NANOMRAC_LAB_PORT=0 NANOMRAC_LAB_WEB_PORT=0 BUILD_DIR="$BUILD_DIR" "$ROOT/deploy/lab.sh" up
  local rc=0
  # The web panel during the run (Debian's Chromium, headless): a viewer's page, its screenshot
  # once the payload has changed (5 s, k = 200000) and the estimates moved.
  panel_shot shot "$OUT_DIR/lab/panel_payload_step.png" 240000 &
  local shot_pid=$!
  panel_ready || rc=$?
  ((rc == 0)) && { (. "$OUT_DIR/lab/env" && /usr/bin/python3 "$ROOT/clients/python/examples/payload_step.py" \
     --out "$OUT_DIR/lab/fig10_remote.png") || rc=$?; }
  wait "$shot_pid" || { log "no screenshot of the panel during the payload-change run ($OUT_DIR/lab/panel_payload_step.json)"; rc=1; }
  if ((rc == 0)); then
    log "the lab's recordings, listed and fetched through the gateway (mrac lab record list / download)"
    # The run's recording (the newest) is complete once the recorder has closed it (its
    # linger: 2 s after the run's end): until the gateway's listing says so, 60 s the bound.
    complete() {
      "$BUILD_DIR/bin/mrac" lab record list --json | /usr/bin/python3 -c \
        'import json,sys; r=json.load(sys.stdin)["recordings"]; print(r[0]["name"] if r and r[0].get("complete") else "")'
    }
    (. "$OUT_DIR/lab/env" && name="" &&
       for _ in $(seq 120); do name=$(complete) && [[ -n $name ]] && break; sleep 0.5; done &&
       { [[ -n $name ]] || { log "no complete recording listed within 60 s of the run's end"; false; }; } &&
       "$BUILD_DIR/bin/mrac" lab record list &&
       "$BUILD_DIR/bin/mrac" lab record download "$name" -o "$OUT_DIR/lab/remote_run.mcap" &&
       "$BUILD_DIR/bin/mrac" report "$OUT_DIR/lab/remote_run.mcap" --plot "$OUT_DIR/lab/remote_run") || rc=$?
  fi
  if ((rc == 0)); then
    log "a raster scan through the gateway (mrac lab scan), the panel drawing its frame"
    panel_shot scan-shot "$OUT_DIR/lab/panel_scan.png" 32 &
    shot_pid=$!
    panel_ready || rc=$?
    ((rc == 0)) && { (. "$OUT_DIR/lab/env" && lease=$("$BUILD_DIR/bin/mrac" lab lease acquire --ttl 120) &&
       "$BUILD_DIR/bin/mrac" lab scan --lines 32 --pixels 128 --json >"$OUT_DIR/lab/scan.json" &&
       "$BUILD_DIR/bin/mrac" lab lease release "$lease") || rc=$?; }
    wait "$shot_pid" || { log "no screenshot of the panel during the scan ($OUT_DIR/lab/panel_scan.json)"; rc=1; }
  fi
  LAB_DIR="$OUT_DIR/lab" "$ROOT/deploy/lab.sh" down
  ((rc == 0)) || { log "the remote run failed (logs in $OUT_DIR/lab/logs)"; return "$rc"; }
  log "outputs: $(cd "$OUT_DIR" && ls | tr '\n' ' ')"
}

test_job() {
  log "running the test suite (-j$TEST_JOBS)"
  ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$TEST_JOBS" --timeout 600
}

case "${1:-}" in
  main) install_missing test; build; npm_packages; main_job ;;
  test) install_missing test; build; npm_packages; test_job ;;
  build) install_missing; build ;;
  compose) install_missing; build; BUILD_DIR="$BUILD_DIR" "$ROOT/deploy/compose.sh" demo ;;
  *) echo "usage: $0 main|test|build|compose" >&2; exit 2 ;;
esac
