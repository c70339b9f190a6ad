#!/usr/bin/env bash
# The local base image for the runtime image, made without Docker Hub: Debian bookworm
# (debootstrap --variant=minbase, from the mirror apt already uses) with the runtime
# packages of runtime-packages.txt, slimmed, imported as nanomrac/bookworm-runtime:<key>.
#
#   deploy/docker/make_base_image.sh            prints the image's name (makes it if missing)
#
# Cached: the tag is a hash of this script and the package list, so a second call is
# instant, and a changed list makes a new image. Where Docker Hub is reachable, the
# Dockerfile's default (FROM debian:bookworm + apt-get) makes the same image instead.
# Environment: DOCKER (docker), NANOMRAC_DEBIAN_MIRROR (default: the first deb.debian.org-
# style URI of apt's sources), NANOMRAC_BASE_CACHE (/var/cache/nanomrac).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
DOCKER="${DOCKER:-docker}"
log() { printf '[base-image] %s\n' "$*" >&2; }

mapfile -t pkgs < <(grep -v -E '^\s*(#|$)' "$HERE/runtime-packages.txt")
key=$(cat "$HERE/make_base_image.sh" "$HERE/runtime-packages.txt" | sha256sum | cut -c1-12)
image="nanomrac/bookworm-runtime:$key"
if "$DOCKER" image inspect "$image" >/dev/null 2>&1; then
  echo "$image"
  exit 0
fi

command -v debootstrap >/dev/null || { log "debootstrap is missing (apt-get install debootstrap)"; exit 1; }
mirror="${NANOMRAC_DEBIAN_MIRROR:-}"
if [[ -z $mirror ]]; then
  # deb822 sources (Debian 12's default) or one-line sources.list entries.
  mirror=$(cat /etc/apt/sources.list.d/*.sources 2>/dev/null | awk '/^URIs:/ && $2 !~ /security/ {print $2; exit}')
  [[ -n $mirror ]] || mirror=$(awk '$1 == "deb" && $0 !~ /security/ {for (i = 2; i <= NF; i++) if ($i ~ /^https?:/) {print $i; exit}}' \
    /etc/apt/sources.list 2>/dev/null)
  [[ -n $mirror ]] || { log "no Debian mirror found in apt's sources: set NANOMRAC_DEBIAN_MIRROR"; exit 1; }
fi
cache="${NANOMRAC_BASE_CACHE:-/var/cache/nanomrac}"
mkdir -p "$cache"
root=$(mktemp -d "$cache/rootfs.XXXXXX")
trap 'rm -rf "$root"' EXIT
log "debootstrap bookworm from $mirror with ${#pkgs[@]} runtime packages (about 80 s)"
inc=$(IFS=,; echo "${pkgs[*]}")
if ! debootstrap --variant=minbase --include="$inc" bookworm "$root" "$mirror" >"$cache/debootstrap.log" 2>&1; then
  log "debootstrap failed; the end of $cache/debootstrap.log:"
  tail -n 15 "$cache/debootstrap.log" >&2
  exit 1
fi
# Slim: apt's lists and caches, documentation, manuals and locales are not needed to run.
rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/* "$root"/usr/share/doc/* "$root"/usr/share/man/* \
  "$root"/usr/share/info/* "$root"/usr/share/locale/* "$root"/var/log/* "$root"/var/cache/debconf/*-old
log "importing as $image"
tar -C "$root" --numeric-owner -c . | "$DOCKER" import \
  -c 'ENV LANG=C.UTF-8' -c 'CMD ["/bin/bash"]' \
  -m "nanomrac runtime base: debootstrap minbase bookworm + runtime-packages.txt" - "$image" >/dev/null
echo "$image"
