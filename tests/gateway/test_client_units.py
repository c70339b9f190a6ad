"""The Python client's own logic, without a stack: a fake gateway object stands in for Lab's
calls (ctest PythonClient.Units; the generated stubs from NANOMRAC_PYTHON_STUBS)."""
import os
import sys
import threading
import unittest

import grpc

ROOT = os.environ.get("NANOMRAC_SOURCE_DIR") or os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
sys.path.insert(0, os.path.join(ROOT, "clients", "python"))
if os.environ.get("NANOMRAC_PYTHON_STUBS"):
    sys.path.insert(0, os.environ["NANOMRAC_PYTHON_STUBS"])

from nanomrac_lab import Lab, LabError  # noqa: E402
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "support"))
from waiting import wait_for  # noqa: E402

pb = Lab.__init__.__globals__["pb"]


class FakeGateway:
    """The lease calls of one identity, as the gateway answers them: the id shown only to the
    holder, acquiring a lease one holds extends it (the same id)."""

    def __init__(self, held_id=None):
        self.held_id, self.next_id = held_id, 0
        self.renewed, self.released = [], []
        self.lock = threading.Lock()

    def _view(self):
        return pb.Lease(held=self.held_id is not None, holder="op1" if self.held_id else "",
                        lease_id=self.held_id or "", expires_in_s=30.0 if self.held_id else 0.0)

    def get_lease(self):
        with self.lock:
            return self._view()

    def acquire_lease(self, ttl_s=30.0):
        with self.lock:
            if self.held_id is None:
                self.next_id += 1
                self.held_id = "lease-%d" % self.next_id
            return self._view()

    def renew_lease(self, lease_id, ttl_s=30.0):
        with self.lock:
            if lease_id != self.held_id:
                raise LabError(grpc.StatusCode.FAILED_PRECONDITION, "not the holder", "RenewLease")
            self.renewed.append(lease_id)
            return self._view()

    def release_lease(self, lease_id):
        with self.lock:
            if lease_id != self.held_id:
                raise LabError(grpc.StatusCode.FAILED_PRECONDITION, "not the holder", "ReleaseLease")
            self.released.append(lease_id)
            self.held_id = None
            return self._view()


class LeaseContext(unittest.TestCase):
    def test_a_lease_it_acquired_is_released_at_the_end(self):
        gw = FakeGateway()
        with Lab.lease(gw, ttl_s=30.0) as lease:
            self.assertEqual(lease.lease_id, "lease-1")
        self.assertEqual(gw.released, ["lease-1"])
        self.assertIsNone(gw.held_id)

    def test_a_lease_held_before_is_renewed_inside_and_kept_after(self):
        gw = FakeGateway(held_id="from-the-cli")  # e.g. `mrac lab lease acquire` with the same token
        with Lab.lease(gw, ttl_s=0.06) as lease:
            self.assertEqual(lease.lease_id, "from-the-cli")
            wait_for("the lease renewed inside the with block", lambda: gw.renewed, 5.0)
        self.assertIn("from-the-cli", gw.renewed)
        self.assertEqual(gw.released, [])
        self.assertEqual(gw.held_id, "from-the-cli")


if __name__ == "__main__":
    unittest.main()


class FakeRun:
    """GetRun / GetStatus of one run whose time advances as `times` says (None: it ended)."""

    def __init__(self, times):
        self.times, self.i = list(times), 0

    def _run_name(self, run):
        return run

    def get_run(self, name):
        r = pb.Run(name=name)
        if self.times[min(self.i, len(self.times) - 1)] is None:
            r.summary.end = pb.RUN_END_COMPLETED
        return r

    def status(self):
        t = self.times[min(self.i, len(self.times) - 1)]
        self.i += 1
        return pb.StageStatus(run_id=7, run_time_s=t or 0.0)


class WaitByProgress(unittest.TestCase):
    def test_a_slow_run_that_advances_is_waited_for(self):
        # 40 polls of 10 ms, each a little further: longer than stall_s in all, never stalled.
        run = FakeRun([0.001 * i for i in range(40)] + [None])
        done = Lab.wait(run, "runs/7", poll_s=0.01, stall_s=0.1)
        self.assertTrue(done.HasField("summary"))

    def test_a_run_that_stops_advancing_times_out_saying_so(self):
        run = FakeRun([0.0, 0.5] + [0.5] * 1000)
        with self.assertRaises(TimeoutError) as e:
            Lab.wait(run, "runs/7", poll_s=0.01, stall_s=0.1)
        self.assertIn("no progress for 0.1 s", str(e.exception))
        self.assertIn("run time 0.500 s", str(e.exception))
