# Sourced: lease_domain VAR — VAR (exported) becomes a DDS domain id leased from the
# machine's registry (`mrac stack domain`, common/stack/registry.hpp), so that no other
# stack running at once is on it. Needs $BIN (the directory of `mrac`). The lease is held by
# a helper reading a pipe this shell holds open: it ends when the shell and every child that
# inherited the pipe are gone, however they end (SIGKILL included). (A stack that outlives
# its shell: `mrac stack up`, whose keeper holds its lease.)
lease_domain() {
  local var=$1 f id="" fd
  f=$(mktemp "${TMPDIR:-/tmp}/nanomrac-lease.XXXXXX")
  exec {fd}> >(exec "$BIN/mrac" stack domain >"$f" 2>&1)
  # Until the helper has printed its id or its error (an event; 30 s is the bound).
  for _ in $(seq 300); do
    read -r id <"$f" 2>/dev/null || true
    [[ -n $id ]] && break
    sleep 0.1
  done
  rm -f "$f"
  [[ $id =~ ^[0-9]+$ ]] || { echo "no DDS domain lease: ${id:-mrac stack domain printed nothing in 30 s}" >&2; return 1; }
  printf -v "$var" '%s' "$id"
  export "${var?}"
}

# stacks_down DIR: stops every stack of `mrac stack` whose folder is directly in DIR (each
# keeper stops its services and checks that none is left); a cleanup's step, so quiet.
stacks_down() {
  local k
  for k in "$1"/*/keeper.pid; do [[ -f $k ]] && "$BIN/mrac" stack down --dir "$(dirname "$k")" 2>/dev/null; done
  return 0
}
