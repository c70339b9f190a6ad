"""What the Lab client's calls answer beyond the messages themselves: the identification, the
design, the validation and the application of a configuration as objects with named fields,
and the named tuples of the estimates, the sweep and the live iterators."""
import collections

from .stubs import pb


def _numpy():
    import numpy
    return numpy


Estimate = collections.namedtuple("Estimate", "value sigma")
Estimate.__doc__ = "A fitted value and its uncertainty (one standard deviation)."
Mode = collections.namedtuple("Mode", "f_hz zeta gain_um_per_v")
GainPoint = collections.namedtuple("GainPoint", "amplitude_v gain_um_per_v relative_change coherence run")
GainPoint.__doc__ = "A point of Fig. 4's sweep: the gain at the sweep's frequency at one amplitude (V)."
Mode.__doc__ = "A higher vibration mode the fit found (each an Estimate)."


class Identification:
    """The stage's measured frequency response and the fit of eq. (1) (docs/ident.md).

    f_hz, h (complex um/V), coherence: numpy arrays, a line per frequency; magnitude_db and
    phase_deg (unwrapped) from h. b0, a1, a0, f0_hz, zeta, dc_gain_um_per_v: Estimate(value,
    sigma); fc_hz: an Estimate when fitted, else None (fc_used_hz the one the fit assumed);
    modes: [Mode]; run, excitation ("multisine", ...), open_loop, samples; plant: (b0, a1, a0).
    frame(): a pandas DataFrame of the lines when pandas is installed.
    """

    def __init__(self, msg):
        np = _numpy()
        self.message = msg
        self.run = msg.run
        self.excitation = pb.ExcitationKind.Name(msg.excitation)[len("EXCITATION_KIND_"):].lower()
        self.open_loop = msg.open_loop
        self.samples = msg.samples
        self.f_hz = np.array(msg.f_hz)
        self.h = np.array(msg.re) + 1j * np.array(msg.im)
        self.coherence = np.array(msg.coherence)
        self.magnitude_db = 20 * np.log10(np.abs(self.h)) if len(self.h) else np.array([])
        self.phase_deg = np.degrees(np.unwrap(np.angle(self.h))) if len(self.h) else np.array([])
        e = lambda u: Estimate(u.value, u.sigma)
        self.b0, self.a1, self.a0 = e(msg.b0), e(msg.a1), e(msg.a0)
        self.f0_hz, self.zeta, self.dc_gain_um_per_v = e(msg.f0_hz), e(msg.zeta), e(msg.dc_gain_um_per_v)
        self.fc_hz = e(msg.fc_hz) if msg.HasField("fc_hz") else None
        self.fc_used_hz = msg.fc_used_hz
        self.modes = [Mode(e(m.f_hz), e(m.zeta), e(m.gain_um_per_v)) for m in msg.modes]
        self.rms_db, self.rms_deg = msg.rms_db, msg.rms_deg

    @property
    def plant(self):
        """(b0, a1, a0): the fitted stage, as lab.design() and mrac design take it."""
        return (self.b0.value, self.a1.value, self.a0.value)

    def frame(self):
        """The lines as a pandas DataFrame (f_hz, magnitude_db, phase_deg, coherence, h)."""
        import pandas
        return pandas.DataFrame({"f_hz": self.f_hz, "magnitude_db": self.magnitude_db, "phase_deg": self.phase_deg,
                                 "coherence": self.coherence, "h": self.h})

    def __repr__(self):
        return ("Identification(%s: %s, %d lines; b0=%.6g+-%.2g, a1=%.6g+-%.2g, a0=%.6g+-%.2g, f0=%.2f Hz)"
                % (self.run, self.excitation, len(self.f_hz), self.b0.value, self.b0.sigma, self.a1.value, self.a1.sigma,
                   self.a0.value, self.a0.sigma, self.f0_hz.value))


Peak = collections.namedtuple("Peak", "value f_hz")
Peak.__doc__ = "A peak of |S| or |T|: its value and where (Hz)."
Robustness = collections.namedtuple("Robustness", "margin margin_hz satisfied")
Robustness.__doc__ = ("The robustness test eq. (10): margin = ||F Wm delta_m||inf, where (Hz), and whether it is"
                      " satisfied (margin < 1).")
Plant = collections.namedtuple("Plant", "b0 a1 a0")
Plant.__doc__ = "The plant of eq. (1): b0 (um/(s^2 V)), a1 (1/s), a0 (1/s^2)."


class _Wrapped:
    """A message with named, typed views: what the class does not define is the message's."""

    def __init__(self, msg):
        self.message = msg

    def __getattr__(self, name):
        if name == "message":
            raise AttributeError(name)
        return getattr(self.message, name)


class Design(_Wrapped):
    """The MRC design analysis (lab.design, lab.validate(...).design, lab.apply(...).design):
    plant (Plant), fc, fm, fl, fs (Hz), stable, poles (numpy complex array, rad/s: the closed
    loop's), robustness and robustness_with_payload_change (Robustness(margin, margin_hz,
    satisfied): eq. (10)), satisfied (eq. (10) holds), s_peak, t_peak (Peak), s_bandwidth_hz,
    t_bandwidth_hz (None: no -3 dB crossing), theta (theta1, theta2, theta3, c0), bode (the
    points asked for); .message the DesignReport.
    """

    def __init__(self, msg):
        super().__init__(msg)
        np = _numpy()
        self.plant = Plant(msg.plant.b0, msg.plant.a1, msg.plant.a0)
        self.fc, self.fm, self.fl, self.fs = msg.design.fc, msg.design.fm, msg.design.fl, msg.design.fs
        self.poles = np.array(msg.closed_loop_poles_re) + 1j * np.array(msg.closed_loop_poles_im)
        r, rp = msg.robustness, msg.robustness_with_payload_change
        self.robustness = Robustness(r.margin, r.margin_hz, r.satisfied)
        self.robustness_with_payload_change = Robustness(rp.margin, rp.margin_hz, rp.satisfied)
        self.satisfied = r.satisfied
        self.s_peak, self.t_peak = Peak(msg.s_peak.value, msg.s_peak.f_hz), Peak(msg.t_peak.value, msg.t_peak.f_hz)
        self.s_bandwidth_hz = msg.s_bandwidth_hz if msg.HasField("s_bandwidth_hz") else None
        self.t_bandwidth_hz = msg.t_bandwidth_hz if msg.HasField("t_bandwidth_hz") else None

    def __repr__(self):
        return ("Design(fc=%g, fm=%g, fl=%g Hz; stable %s, eq. (10) %s: margin %.3f at %.0f Hz; %d poles)"
                % (self.fc, self.fm, self.fl, self.stable, "satisfied" if self.satisfied else "NOT satisfied",
                   self.robustness.margin, self.robustness.margin_hz, len(self.poles)))


class Validation(_Wrapped):
    """lab.validate's answer: effective (the Configuration the loop would run, every field
    filled in), experiment (the YAML's experiment section as a RunSpec, None when it had
    none), design (Design) and satisfied (eq. (10) holds for it); .message the response."""

    def __init__(self, msg):
        super().__init__(msg)
        self.design = Design(msg.design)
        self.satisfied = self.design.satisfied
        self.experiment = msg.experiment if msg.HasField("experiment") else None


class Applied(_Wrapped):
    """lab.apply's answer: applied (the Configuration in force, with its config_id),
    config_id, result (the loop's CommandResult) and design (Design); .message the response."""

    def __init__(self, msg):
        super().__init__(msg)
        self.design = Design(msg.design)
        self.config_id = msg.applied.config_id


class SampleChunk(collections.namedtuple("SampleChunk", "run_id k t_s r y_m y u gap end_of_run summary")):
    """A batch of lab.iter_samples: numpy arrays k, t_s (s), r, y_m, y (um), u (V); gap (a Gap
    message, or None), end_of_run and summary (the RunSummary, with end_of_run)."""


EstimateRow = collections.namedtuple("EstimateRow", "run_id k t_s b0 a1 a0 normalised_error adapting")
EstimateRow.__doc__ = "An estimate of lab.iter_estimates: theta_hat at sample k (t_s s) and its normalised error."
