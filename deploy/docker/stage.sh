#!/usr/bin/env bash
# What goes into the runtime image, as a root-filesystem overlay (the one list, for both
# Dockerfiles): the six programs (stripped), the QoS profiles and the configurations, and
# the empty directories the services write to.
#
#   deploy/docker/stage.sh BUILD_DIR STAGE_DIR
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
build="${1:?usage: stage.sh BUILD_DIR STAGE_DIR}"
stage="${2:?usage: stage.sh BUILD_DIR STAGE_DIR}"
programs=(mrac mrac-loop mrac-estimator mrac-plant mrac-recorder mrac-gateway)
rm -rf "$stage"
mkdir -p "$stage/rootfs/usr/local/bin" "$stage/rootfs/opt/nanomrac/dds" "$stage/rootfs/opt/nanomrac/configs" \
  "$stage/rootfs/var/lib/nanomrac/recordings" "$stage/rootfs/var/lib/nanomrac/discovery" "$stage/rootfs/run/nanomrac"
for p in "${programs[@]}"; do
  [[ -x $build/bin/$p ]] || { echo "stage.sh: $build/bin/$p missing: build first" >&2; exit 2; }
  strip -o "$stage/rootfs/usr/local/bin/$p" "$build/bin/$p"
done
cp "$ROOT/deploy/dds/profiles.xml" "$stage/rootfs/opt/nanomrac/dds/"
cp "$ROOT"/deploy/configs/*.yaml "$stage/rootfs/opt/nanomrac/configs/"
cp "$ROOT/deploy/docker/Dockerfile.prebuilt" "$stage/Dockerfile"
