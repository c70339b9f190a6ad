"""Lab's calls for the operator lease, and the context that holds it (a mixin of Lab, client.py)."""
import threading

from .errors import LabError
from .stubs import pb


class LeaseCalls:
    # ---------------------------------------------------------------- lease
    def acquire_lease(self, ttl_s=30.0):
        """The operator lease for ttl_s seconds (operator): a Lease; one held by another is a
        LabError FAILED_PRECONDITION naming the holder. (with lab.lease() renews it for you.)

        >>> l = lab.acquire_lease(ttl_s=30)
        >>> l.held, l.holder
        (True, 'admin')
        """
        return self._call("AcquireLease", pb.AcquireLeaseRequest(ttl_s=ttl_s))

    def renew_lease(self, lease_id, ttl_s=30.0):
        """Extends the lease this identity holds.

        >>> lab.renew_lease(l.lease_id, ttl_s=60).expires_in_s > 30
        True
        """
        return self._call("RenewLease", pb.RenewLeaseRequest(lease_id=lease_id, ttl_s=ttl_s))

    def release_lease(self, lease_id):
        """Frees the lease this identity holds.

        >>> lab.release_lease(l.lease_id).held
        False
        """
        return self._call("ReleaseLease", pb.ReleaseLeaseRequest(lease_id=lease_id))

    def break_lease(self, reason=""):
        """Breaks whoever holds the lease (admin; audited with the reason).

        >>> lab.break_lease("the documentation's example").held
        False
        """
        return self._call("BreakLease", pb.BreakLeaseRequest(reason=reason))

    def get_lease(self):
        """Who holds the operator lease (its lease_id only when it is this identity).

        >>> lab.get_lease().held
        False
        """
        return self._call("GetLease", pb.GetLeaseRequest())

    def lease(self, ttl_s=30.0):
        """Context manager: holds the operator lease, renewing it every ttl/3 while inside.
        On exit it releases the lease only if it acquired it: one this identity already held
        (e.g. from `mrac lab lease acquire` with the same token) is kept.

        >>> with lab.lease(ttl_s=10) as held:
        ...     held.holder, lab.get_lease().held
        ('admin', True)
        >>> lab.get_lease().held
        False
        """
        return _LeaseContext(self, ttl_s)


class _LeaseContext:
    def __init__(self, lab, ttl_s):
        self.lab, self.ttl_s, self.lease = lab, ttl_s, None
        self.acquired = False  # True: this context acquired the lease and releases it on exit
        self._stop = threading.Event()
        self._thread = None

    def __enter__(self):
        # The gateway shows a lease's id only to its holder, and acquiring a lease one holds
        # extends it (the same id): held before with the id acquire returns = not ours to release.
        before = self.lab.get_lease()
        self.lease = self.lab.acquire_lease(self.ttl_s)
        self.acquired = not (before.held and before.lease_id and before.lease_id == self.lease.lease_id)
        self._thread = threading.Thread(target=self._renew, daemon=True)
        self._thread.start()
        return self.lease

    def _renew(self):
        while not self._stop.wait(self.ttl_s / 3.0):
            try:
                self.lab.renew_lease(self.lease.lease_id, self.ttl_s)
            except LabError:
                return

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        if not self.acquired:
            return
        try:
            self.lab.release_lease(self.lease.lease_id)
        except LabError:
            pass
