"""The Lab client's errors and warnings: a refused call, and a realtime run that missed periods."""
import warnings

class LabError(Exception):
    """A refused or failed call: .code (a grpc.StatusCode), .details (the reason, naming the
    bad value and its range), .method.

    >>> try:
    ...     with lab.lease():
    ...         lab.start_run("payload-step", fr_hz=5000.0)
    ... except LabError as e:
    ...     print(e.code.name, "fr_hz" in e.details)
    INVALID_ARGUMENT True
    """

    def __init__(self, code, details, method=""):
        super().__init__("%s: %s: %s" % (method, code.name, details))
        self.code, self.details, self.method = code, details, method


# A realtime run that missed more than this fraction of its periods is warned of (the loop
# faults it above its own loop.rt.max_missed_fraction).
WARN_MISSED_FRACTION = 0.01


class MissedPeriodsWarning(UserWarning):
    """A realtime run missed periods: it ran another controller than the one designed for Ts."""


def warn_missed(fraction, what):
    """Warns (MissedPeriodsWarning) when `what` missed more than WARN_MISSED_FRACTION of its periods."""
    if fraction > WARN_MISSED_FRACTION:
        warnings.warn("%s missed %.1f %% of its periods (realtime): it ran another controller than the one designed "
                      "for its sampling period" % (what, 100.0 * fraction), MissedPeriodsWarning, stacklevel=3)
