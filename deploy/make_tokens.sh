#!/usr/bin/env bash
# Bearer tokens for mrac-gateway: one random token per NAME:ROLE, the gateway's token file
# with only their SHA-256 hashes, and one file per token for its client.
#
#   deploy/make_tokens.sh DIR NAME:ROLE [NAME:ROLE ...]   (ROLE: viewer | operator | admin)
#
# Writes DIR/tokens ('<name> <role> sha256:<hex>' lines, mode 600) and DIR/NAME.token (the
# token itself, mode 600). Run again to add names; a name already present keeps its token.
set -euo pipefail
dir="${1:?usage: make_tokens.sh DIR NAME:ROLE ...}"
shift
(($#)) || { echo "make_tokens.sh: give at least one NAME:ROLE" >&2; exit 2; }
mkdir -p "$dir"
umask 077
touch "$dir/tokens"
for spec in "$@"; do
  name="${spec%%:*}" role="${spec#*:}"
  [[ $name =~ ^[A-Za-z0-9_.@-]{1,64}$ ]] || { echo "make_tokens.sh: name '$name': use [A-Za-z0-9_.@-], at most 64" >&2; exit 2; }
  case "$role" in viewer | operator | admin) ;; *) echo "make_tokens.sh: role '$role' (allowed: viewer, operator, admin)" >&2; exit 2 ;; esac
  if grep -q "^$name " "$dir/tokens"; then continue; fi
  token="$(openssl rand -hex 32)"
  printf '%s' "$token" >"$dir/$name.token"
  printf '%s %s sha256:%s\n' "$name" "$role" "$(printf '%s' "$token" | sha256sum | cut -d' ' -f1)" >>"$dir/tokens"
done
chmod 600 "$dir/tokens" "$dir"/*.token
