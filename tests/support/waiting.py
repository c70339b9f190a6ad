"""Waiting in the Python tests (the gateway's, the compose test's) is waiting on an event with
a deadline, as tests/support/wait.hpp is for the C++ tests: a wait that reaches its deadline
fails and says what it waited for, how long, and what it saw last."""
import time

POLL_S = 0.05


POLL_S = 0.05


def wait_for(what, done, timeout, seen=None):
    """Waiting on an event with a deadline: until done() returns a true value (returned), for
    at most `timeout` s; then AssertionError "waited N s for WHAT; saw: SEEN()" (seen()
    optional; an exception done() raises counts as not yet, and is what was seen). What nobody
    signals (a file, a status a service publishes at its period, an RPC's answer) is polled,
    here only, every POLL_S; done() is tried once more at the deadline."""
    end = time.monotonic() + timeout
    last = None
    while True:
        try:
            v = done()
            if v:
                return v
        except Exception as e:  # noqa: BLE001 - not yet; said if it stays so
            last = repr(e)
        if time.monotonic() >= end:
            try:
                v = done()
                if v:
                    return v
            except Exception as e:  # noqa: BLE001
                last = repr(e)
            saw = seen() if seen else last
            raise AssertionError("waited %s s for %s%s" % (timeout, what, "; saw: %s" % saw if saw else ""))
        time.sleep(POLL_S)  # the poll of a condition nobody signals; `timeout` bounds it
