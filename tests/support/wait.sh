# shellcheck shell=bash
# Waiting in the shell tests (tests/deploy/*.sh) is waiting on an event with a deadline, as
# tests/support/wait.hpp and waiting.py are for the C++ and Python tests: a wait that reaches
# its deadline says what it waited for and how long, and returns 1 (the caller fails, naming
# what it saw).

# wait_until WHAT SECONDS CMD...: until CMD succeeds, for at most SECONDS (tried once more at
# the deadline). What nobody signals (a line in a log, a file, a bound port) is polled, here
# only, every 50 ms.
wait_until() {
  local what=$1 secs=$2 end
  shift 2
  end=$(($(date +%s%N) + secs * 1000000000))
  until "$@"; do
    if (($(date +%s%N) >= end)); then
      "$@" && return 0
      echo "waited $secs s for $what" >&2
      return 1
    fi
    sleep 0.05  # the poll of a condition nobody signals; the deadline bounds it
  done
}

# stop_pids PID...: SIGTERM to each, until all have ended (5 s the bound), then SIGKILL to any
# still running. For the cleanups' own children (their exit is not awaited otherwise).
stop_pids() {
  (($#)) || return 0
  kill -TERM "$@" 2>/dev/null || true
  _none_alive() { local p; for p in "$@"; do kill -0 "$p" 2>/dev/null && return 1; done; return 0; }
  wait_until "pids $* to end after SIGTERM" 5 _none_alive "$@" 2>/dev/null || kill -KILL "$@" 2>/dev/null || true
}
