#!/usr/bin/python3
"""A viewer's design grid searches beside a lockstep run (docs/benchmarks.md, issue 18).

Starts a private stack (tests/gateway/stack.py: plant, estimator, loop, gateway on
loopback), then runs the same lockstep run ROUNDS times undisturbed and ROUNDS times while
four viewer clients keep asking for grid searches (each retrying 0.2 s after a refusal),
alternating, and prints each run's wall time and the ratio of the medians (disturbed /
undisturbed). A number, not a test.

    /usr/bin/python3 tests/bench/design_load_bench.py [ROUNDS] [DURATION_S]   (3, 2)
"""
import os
import statistics
import sys
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "gateway"))
from stack import Stack  # noqa: E402

import grpc  # noqa: E402

ROUNDS = int(sys.argv[1]) if len(sys.argv) > 1 else 3
DURATION = float(sys.argv[2]) if len(sys.argv) > 2 else 2.0
YAML = """experiment: {name: stationary-1}
twin: {mode: twin, seed: 1}
loop: {clock: lockstep, daq: dds, daq_timeout_ms: 10000}
"""


def timed_run(op):
    t0 = time.monotonic()
    run = op.start_run("stationary-1", duration_s=DURATION)
    done = op.wait(run, timeout=600, poll_s=0.05)
    assert done.summary.end == 1, done.summary  # RUN_END_COMPLETED
    return time.monotonic() - t0


def main():
    st = Stack(offset=9, config_yaml=YAML)
    try:
        st.start_services(recorder=False)
        st.start_gateway()
        st.wait_healthy()
        pb = __import__("nanomrac.lab.v1.lab_pb2", fromlist=["x"])
        op = st.lab("op1")
        stop = threading.Event()
        counts = {"ok": 0, "busy": 0}

        def viewer():
            v = st.lab("viewer")
            req = pb.SearchDesignGridRequest()
            while not stop.is_set():
                try:
                    v.stub.SearchDesignGrid(req, metadata=v._md, timeout=120)
                    counts["ok"] += 1
                except grpc.RpcError as e:
                    counts["busy"] += e.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
                    time.sleep(0.2)

        quiet, loaded = [], []
        with op.lease(ttl_s=600):
            timed_run(op)  # warm-up
            for _ in range(ROUNDS):
                quiet.append(timed_run(op))
                stop.clear()
                threads = [threading.Thread(target=viewer) for _ in range(4)]
                for t in threads:
                    t.start()
                time.sleep(0.5)
                loaded.append(timed_run(op))
                stop.set()
                for t in threads:
                    t.join()
        q, l = statistics.median(quiet), statistics.median(loaded)
        print("lockstep run of %.1f s: undisturbed %s s, with 4 viewers' grid searches %s s" %
              (DURATION, " ".join("%.2f" % x for x in quiet), " ".join("%.2f" % x for x in loaded)))
        print("grid searches answered %d, refused (busy) %d" % (counts["ok"], counts["busy"]))
        print("ratio of medians (with / without): %.3f" % (l / q))
    finally:
        st.close()


if __name__ == "__main__":
    main()
