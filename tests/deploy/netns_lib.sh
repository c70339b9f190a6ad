# Sourced by the tests of tests/deploy/: three "hosts" as network namespaces ($P the
# plant's, $C the loop's, $G the gateway's and recorder's) on 198.18.N.1-3/24, joined by
# veth pairs through a bridge in a fourth ($SW) whose nftables table `bridge nanomrac`
# drops every multicast packet (a network without multicast: Fast DDS sends multicast out
# of each interface, route or not, so it is dropped on the wire). Defines fail, skip,
# in_ns, stack_up (services as a stack of `mrac stack`, each in its host's namespace), start
# (another daemon in a namespace, by pid), netns_stack, netns_loss/netns_dropped,
# cleanup on exit (the stacks, processes by pid, then whatever still runs in a namespace, the
# namespaces — and with them the veths and the bridge —, the folder $W; NANOMRAC_KEEP_FAILED=DIR
# keeps a copy of $W there when a check fails). Needs root; exit 77 (skip) when the kernel or sandbox refuses
# namespaces, veths, bridges or nftables.
[[ $(id -u) -eq 0 ]] || { echo "SKIP: network namespaces need root"; exit 77; }
# Installing is the README commands' job (deploy/nanomrac.sh test installs both), never a test's.
for b in fast-discovery-server nft; do
  command -v "$b" >/dev/null || { echo "SKIP: $b is not installed (fastdds-tools, nftables: deploy/nanomrac.sh test installs them)"; exit 77; }
done
# Names and addresses of this test alone, so that the namespace tests run beside each other:
# the namespaces carry the test's tag (tests/support/checked_run.py checks those it made), the
# hosts' subnet is the number of the test's leased DDS domain (below).
TAG="nm${NANOMRAC_TEST_TAG#nanomrac-test.}"
[[ -n ${NANOMRAC_TEST_TAG:-} ]] || TAG="nm$$"
SW="${TAG}s"; P="${TAG}p"; C="${TAG}c"; G="${TAG}g"
W="$(mktemp -d "${TMPDIR:-/tmp}/nanomrac-${NETNS_TEST:-netns}.XXXXXX")"
# shellcheck source=tests/support/wait.sh
. "$ROOT/tests/support/wait.sh"
pids=()
fail() {
  echo "FAIL: $*"
  [[ -n ${NANOMRAC_KEEP_FAILED:-} ]] && cp -r "$W" "$NANOMRAC_KEEP_FAILED"
  for f in "$W"/*.log "$W"/*/logs/*.log; do [[ -f $f ]] && { echo "--- $f"; tail -n 5 "$f"; }; done
  exit 1
}
cleanup() {
  # The stacks (mrac stack: their keepers stop their services and check that none is left),
  # then the other daemons by pid.
  stacks_down "$W"
  stop_pids "${pids[@]}"
  # Whatever still runs inside a namespace (a child of a child) goes with it.
  for n in "$P" "$C" "$G" "$SW"; do
    for p in $(ip netns pids "$n" 2>/dev/null); do kill -KILL "$p" 2>/dev/null || true; done
    ip netns del "$n" 2>/dev/null || true
  done
  rm -rf "$W"
}
trap cleanup EXIT

# shellcheck source=deploy/stack_lease.sh
. "$ROOT/deploy/stack_lease.sh"
lease_domain NANOMRAC_DOMAIN || fail "no DDS domain"
NET="198.18.$NANOMRAC_DOMAIN"  # domains 1..232: one /24 of 198.18.0.0/16 each

# The network: a bridge in $SW, one veth pair per host namespace. A kernel or sandbox
# that refuses namespaces, veths, bridges or nftables is a skip that says why, not a pass.
skip() { echo "SKIP: $*"; exit 77; }
ip netns add "$SW" 2>"$W/netns.err" || skip "cannot create a network namespace here: $(cat "$W/netns.err")"
ip -n "$SW" link set lo up
ip -n "$SW" link add br0 type bridge 2>"$W/br.err" || skip "cannot create a bridge: $(cat "$W/br.err")"
ip -n "$SW" link set br0 up
i=0
for n in "$P" "$C" "$G"; do
  i=$((i + 1))
  ip netns add "$n"
  ip link add "v$n" type veth peer name "b$n" 2>"$W/veth.err" || skip "cannot create a veth pair: $(cat "$W/veth.err")"
  ip link set "v$n" netns "$n"
  ip link set "b$n" netns "$SW"
  ip -n "$SW" link set "b$n" master br0 up
  ip -n "$n" addr add "$NET.$i/24" dev "v$n"
  ip -n "$n" link set "v$n" up
  ip -n "$n" link set lo up
done
ip -n "$G" route get "$NET.1" >/dev/null || fail "no unicast route between the namespaces"
# The switch drops multicast (Fast DDS sends it out of each interface, route or not).
ip netns exec "$SW" nft -f - 2>"$W/nft.err" <<NFT || skip "nftables cannot filter the bridge here: $(cat "$W/nft.err")"
table bridge nanomrac {
  chain forward {
    type filter hook forward priority 0; policy accept;
    ip daddr 224.0.0.0/4 counter drop
  }
}
NFT

export NANOMRAC_DDS_PROFILES="$ROOT/deploy/dds/profiles.xml"
# The discovery servers: UDP only (no /dev/shm segments left by a killed one), the services' lease.
DS_PROFILE="nanomrac_discovery_server@$NANOMRAC_DDS_PROFILES"
# Hosts in namespaces without DDS Security: an open domain must be asked for on the network
# (it is bound to loopback otherwise; docs/security.md).
export NANOMRAC_DDS_OPEN=network
in_ns() { local n=$1; shift; ip netns exec "$n" "$@"; }
# The services run as stacks of the project's launcher (mrac stack, its --netns for the host
# each service is on): stack_up DIR ARGS... starts one in $W/DIR (its logs in $W/DIR/logs),
# on this test's domain, without waiting (the tests wait with `mrac ctl wait` from a host).
stack_up() {
  local d=$1; shift
  "$BIN/mrac" stack up --no-wait --dir "$W/$d" --domain "$NANOMRAC_DOMAIN" "$@" 2>"$W/$d.up.log" ||
    fail "mrac stack up $*: $(cat "$W/$d.up.log")"
}
start() {  # start NS NAME CMD...: a daemon that is no service (a discovery server) in a namespace (cwd $W), its log in $W/NAME.log
  local n=$1 name=$2; shift 2
  (cd "$W" && exec ip netns exec "$n" "$@" >"$W/$name.log" 2>&1 </dev/null) & pids+=($!)
  eval "pid_$name=$!"
}

# wait_closed RUN_ID: until the recorder's log says it closed the run's file (it closes it
# 2 s after the run's summary: the linger), 60 s the bound — an event, not a pause.
wait_closed() {
  local pat="closed $W/rec/run-$(printf '%06d' "$1")-"
  wait_until "the recorder to close run $1's file" 60 grep -qF "$pat" "$W/stack/logs/recorder.log" ||
    fail "the recorder did not close run $1's file within 60 s"
}
# wait_k K: until the loop's status (read from the recorder's host) says a run is active and
# past sample K — mid-run, by the run's own clock, not the wall's; 120 s the bound. One
# follower of the status (mrac ctl status --follow: every status, about every 100 ms), not a
# new participant per look: an idle machine runs a lockstep second in under a second.
wait_k() {
  local ok=0
  # (The follower ends on SIGPIPE once the reader has what it waited for: its status is not
  # the answer.)
  { timeout 120 ip netns exec "$G" "$BIN/mrac" ctl --timeout 120 status --follow 2>/dev/null || true; } | /usr/bin/python3 -c '
import json, sys
for line in sys.stdin:
    s = json.loads(line)
    if s["state"] == "active" and s["k"] >= int(sys.argv[1]):
        sys.exit(0)
sys.exit(1)' "$1" && ok=1
  ((ok)) || fail "no active run past sample $1 within 120 s"
}
# wait_bound NS PORT: until a UDP socket is bound to PORT in namespace NS (a discovery
# server up: it binds 0.0.0.0:PORT), 10 s the bound.
wait_bound() {
  _bound() { in_ns "$1" ss -Hlun "sport = :$2" | grep -q .; }
  wait_until "UDP port $2 bound in $1" 10 _bound "$1" "$2" || fail "nothing bound UDP port $2 in $1 within 10 s"
}
# netns_loss PERCENT (0: none): every forwarded unicast packet between the hosts dropped
# with that chance (nftables numgen in the bridge's namespace; the kernel has no netem).
netns_loss() {
  ip netns exec "$SW" nft delete table bridge nmloss 2>/dev/null || true
  [[ $1 -eq 0 ]] && return 0
  ip netns exec "$SW" nft -f - <<NFT
table bridge nmloss {
  chain forward {
    type filter hook forward priority 10; policy accept;
    ip daddr $NET.0/24 numgen random mod 100 < $1 counter drop
  }
}
NFT
}
netns_dropped() { ip netns exec "$SW" nft list table bridge nmloss | sed -n 's/.*packets \([0-9]*\).*/\1/p'; }
# netns_stack [ARGS...]: the services through a discovery server on $C — mrac-plant on $P, the
# discovery server, mrac-estimator and mrac-loop on $C, mrac-recorder (into $W/rec) on $G — one
# stack in $W/stack (mrac stack ARGS: e.g. --arg loop:--config --arg loop:FILE).
netns_stack() {
  export NANOMRAC_DISCOVERY_SERVERS="$NET.2:11811"
  start "$C" discovery fast-discovery-server -i 0 -l "$NET.2" -p 11811 -b -x "$DS_PROFILE"
  wait_bound "$C" 11811  # the server up before its clients start
  stack_up stack --services plant,estimator,loop,recorder --netns "plant:$P" --netns "estimator:$C" \
    --netns "loop:$C" --netns "recorder:$G" --recordings "$W/rec" --arg recorder:--no-sync "$@"
}
