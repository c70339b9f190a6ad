"""The Lab client (see the package docstring)."""
import collections
import json
import os
import sys
import threading
import time
import uuid
import warnings

import grpc


def load_stubs():
    """Imports the generated modules (lab_pb2, lab_pb2_grpc, health_pb2, health_pb2_grpc)."""
    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [os.environ.get("NANOMRAC_PYTHON_STUBS", ""),
                  os.path.join(here, "..", "..", "..", "build", "python")]
    for c in candidates:
        if c and os.path.isdir(os.path.join(c, "nanomrac", "lab", "v1")) and c not in sys.path:
            sys.path.insert(0, c)
            break
    try:
        from nanomrac.lab.v1 import lab_pb2, lab_pb2_grpc  # noqa: E402
        from nanomrac_std.health.v1 import health_pb2, health_pb2_grpc  # noqa: E402
    except ImportError as e:  # pragma: no cover - a clear message instead of a traceback
        raise ImportError("nanomrac_lab: the generated stubs are missing (build the project, or set "
                          "NANOMRAC_PYTHON_STUBS to the build's python directory): %s" % e)
    return lab_pb2, lab_pb2_grpc, health_pb2, health_pb2_grpc


pb, pb_grpc, health_pb2, health_pb2_grpc = load_stubs()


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


def _read(path):
    with open(path, "rb") as f:
        return f.read()


def _numpy():
    import numpy
    return numpy


_BUILTIN_PRESETS = {"payload-step", "stationary-1", "stationary-2", "stationary-3"}
_RUN_FIELDS = {"reference", "amplitude_um", "fr_hz", "duration_s", "payload_at_start", "change_time_s",
               "no_payload_change", "adapt", "initial_estimate_scale", "initial_estimate", "clock",
               "lines", "pixels", "frames", "turnaround", "slow_range_um", "slow",
               "move_axis", "distance_um", "velocity_um_s", "acceleration_um_s2", "jerk_um_s3", "step", "hold_s",
               "settle_band_pct", "table_x", "table_y", "table_z", "table_divider", "table_repeats", "table_interpolate",
               "excitation", "open_loop", "excitation_amplitude", "excitation_offset", "f_lo_hz", "f_hi_hz",
               "excitation_period", "excitation_periods", "excitation_settle_periods", "excitation_lines",
               "excitation_cycles", "excitation_settle_s", "excitation_seed"}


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


class Lab:
    """A connection to mrac-gateway.

    server: host:port ($NANOMRAC_SERVER); token or token_file ($NANOMRAC_TOKEN_FILE); ca: the CA
    certificate that signed the gateway's ($NANOMRAC_CA); client_cert/client_key for mutual TLS;
    insecure=True for a plaintext gateway on loopback. timeout: seconds per unary call; options:
    gRPC channel arguments.
    """

    def __init__(self, server=None, token=None, ca=None, token_file=None, client_cert=None, client_key=None,
                 insecure=False, timeout=10.0, options=None):
        server = server or os.environ.get("NANOMRAC_SERVER", "127.0.0.1:50051")
        if token is None:
            token_file = token_file or os.environ.get("NANOMRAC_TOKEN_FILE")
            if not token_file:
                raise ValueError("no token: pass token= or token_file=, or set NANOMRAC_TOKEN_FILE")
            token = _read(token_file).decode().strip()
        self._md = (("authorization", "Bearer " + token),)
        self.timeout = timeout
        if insecure:
            self._channel = grpc.insecure_channel(server, options=options)
        else:
            ca = ca or os.environ.get("NANOMRAC_CA")
            creds = grpc.ssl_channel_credentials(
                root_certificates=_read(ca) if ca else None,
                private_key=_read(client_key) if client_key else None,
                certificate_chain=_read(client_cert) if client_cert else None)
            self._channel = grpc.secure_channel(server, creds, options=options)
        self.stub = pb_grpc.LabStub(self._channel)
        self.health_stub = health_pb2_grpc.HealthStub(self._channel)
        self.pb = pb

    def close(self):
        """Closes the channel (a with block does it on exit).

        >>> with Lab(SERVER, token_file=VIEWER_TOKEN, ca=CA) as viewer:   # a viewer's token
        ...     viewer.status().loop_reachable
        True
        >>> viewer = Lab(SERVER, token_file=VIEWER_TOKEN, ca=CA)
        >>> viewer.health()
        'SERVING'
        >>> viewer.close()
        """
        self._channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---------------------------------------------------------------- plumbing
    def _call(self, method, request, timeout=None):
        try:
            return getattr(self.stub, method)(request, metadata=self._md, timeout=timeout or self.timeout)
        except grpc.RpcError as e:
            raise LabError(e.code(), e.details(), method) from None

    def _mutate(self, method, request, request_id=None):
        request.request_id = request_id or uuid.uuid4().hex
        return self._call(method, request)

    @staticmethod
    def _source(config):
        """A ConfigSource from a dict, YAML text or a YAML file's path."""
        if isinstance(config, pb.Configuration):
            return pb.ConfigSource(config=config)
        if isinstance(config, dict):
            return pb.ConfigSource(yaml=json.dumps(config))  # JSON is YAML
        if isinstance(config, str) and "\n" not in config and os.path.isfile(config):
            return pb.ConfigSource(yaml=_read(config).decode())
        if isinstance(config, str):
            return pb.ConfigSource(yaml=config)
        raise TypeError("config: a dict, YAML text, a path or a lab_pb2.Configuration")

    @staticmethod
    def _run_name(run):
        if run is None:
            return ""
        if hasattr(run, "name"):
            return run.name
        if isinstance(run, int):
            return "runs/%d" % run
        return str(run)

    @staticmethod
    def _axis(axis):
        """An axis as the wire numbers it: 0/'x', 1/'y' (a raster's slow axis), 2/'z'."""
        names = {"x": 0, "y": 1, "z": 2}
        if isinstance(axis, str):
            if axis not in names:
                raise ValueError("axis = %r is unknown (allowed: x, y, z)" % axis)
            return names[axis]
        if isinstance(axis, bool) or not isinstance(axis, int) or not 0 <= axis <= 2:
            raise ValueError("axis = %r is out of range [0, 2] (0 x, 1 y, 2 z)" % (axis,))
        return axis

    # ---------------------------------------------------------------- status, health
    def status(self):
        """The stage's StageStatus: state, run, tracking, estimate, counters, nodes, lease.

        >>> s = lab.status()
        >>> s.loop_reachable, s.state == pb.NODE_STATE_INACTIVE
        (True, True)
        """
        return self._call("GetStatus", pb.GetStatusRequest())

    def watch(self, period_ms=500):
        """Yields StageStatus messages every period_ms and at once on a change, until closed.

        >>> w = lab.watch(period_ms=100)
        >>> next(w).loop_reachable
        True
        >>> w.close()
        """
        try:
            for s in self.stub.WatchStatus(pb.WatchStatusRequest(period_ms=period_ms), metadata=self._md):
                yield s
        except grpc.RpcError as e:
            if e.code() != grpc.StatusCode.CANCELLED:
                raise LabError(e.code(), e.details(), "WatchStatus") from None

    def health(self, service=""):
        """'SERVING' or 'NOT_SERVING' (grpc.health.v1; no token needed).

        >>> lab.health()
        'SERVING'
        """
        r = self.health_stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=self.timeout)
        return health_pb2.HealthCheckResponse.ServingStatus.Name(r.status)

    # ---------------------------------------------------------------- configuration, design
    def config(self):
        """The Configuration in force (every field; its config_id).

        >>> c = lab.config()
        >>> c.design.fs, c.config_id > 0
        (40000.0, True)
        """
        return self._call("GetConfig", pb.GetConfigRequest())

    def validate(self, config):
        """Checks a configuration (a dict, YAML text, a YAML file's path or a Configuration) and
        analyses its design, applying nothing: a Validation (effective, experiment, design,
        satisfied). A bad value is a LabError INVALID_ARGUMENT naming it.

        >>> v = lab.validate({"design": {"fc": 1100, "fm": 900}})
        >>> v.satisfied, v.design.stable, v.effective.design.fc
        (True, True, 1100.0)
        >>> v.design.poles.dtype, bool(all(v.design.poles.real < 0))
        (dtype('complex128'), True)
        >>> lab.validate({"design": {"fc": -1}})
        Traceback (most recent call last):
        ...
        nanomrac_lab.client.LabError: ValidateConfig: INVALID_ARGUMENT: ...design.fc...
        """
        return Validation(self._call("ValidateConfig", pb.ValidateConfigRequest(source=self._source(config))))

    def apply(self, config, request_id=None):
        """Validates and applies a configuration (admin, with the lease): an Applied (applied,
        config_id, result, design).

        >>> with lab.lease():
        ...     a = lab.apply(lab.config())    # the one in force, again
        >>> a.result.accepted, a.config_id > 0, a.design.satisfied
        (True, True, True)
        """
        return Applied(self._mutate("ApplyConfig", pb.ApplyConfigRequest(source=self._source(config)), request_id))

    def design(self, b0=None, a1=None, a0=None, fc=None, fm=None, fl=None, fs=None, bode_points=0, **kw):
        """The MRC design analysis of a plant (default: Table I with the payload) and tuning
        (default: Table II), as `mrac design`: a Design (poles as complex numbers, eq. (10)'s
        satisfied flag, S and T peaks and bandwidths, theta_c, bode_points of T, S and Wm).

        >>> d = lab.design(fc=1100, fm=900)
        >>> d.satisfied, d.stable, d.robustness.margin < 1
        (True, True, True)
        >>> d.plant
        Plant(b0=1970000.0, a1=127.0, a0=18100000.0)
        """
        req = pb.AnalyzeDesignRequest(bode_points=bode_points, **kw)
        if b0 is not None or a1 is not None or a0 is not None:
            req.plant.CopyFrom(pb.PlantParameters(b0=b0 or 1.97e6, a1=a1 or 127.0, a0=a0 or 18.1e6))
        for k, v in (("fc", fc), ("fm", fm), ("fl", fl), ("fs", fs)):
            if v is not None:
                setattr(req.design, k, v)
        return Design(self._call("AnalyzeDesign", req, timeout=max(self.timeout, 60)))

    # ---------------------------------------------------------------- runs
    @staticmethod
    def _spec(preset, fields, what):
        """A RunSpec of a built-in preset (or none) with fields set; the fields' names checked."""
        unknown = set(fields) - _RUN_FIELDS
        if unknown:
            raise TypeError("%s: unknown fields %s (allowed: %s)" % (what, sorted(unknown), sorted(_RUN_FIELDS)))
        spec = pb.RunSpec(preset=preset or "")
        for k, v in fields.items():
            if k == "initial_estimate":
                spec.initial_estimate.CopyFrom(pb.PlantParameters(b0=v[0], a1=v[1], a0=v[2]))
            elif k == "clock" and isinstance(v, str):
                spec.clock = pb.ClockMode.Value("CLOCK_MODE_" + v.upper())
            elif k == "reference" and isinstance(v, str):
                spec.reference = pb.Reference.Value("REFERENCE_" + v.upper())
            elif k == "excitation" and isinstance(v, str):
                spec.excitation = pb.ExcitationKind.Value("EXCITATION_KIND_" + v.upper())
            elif k == "slow" and isinstance(v, str):
                spec.slow = pb.SlowMode.Value("SLOW_MODE_" + v.upper())
            elif k == "move_axis":
                spec.move_axis = Lab._axis(v) + 1  # STAGE_AXIS_X = 1, _Y = 2, _Z = 3
            else:
                setattr(spec, k, v)
        return spec

    @staticmethod
    def _notes(sample=None, operator=None, notes=None, tags=None):
        return pb.RunNotes(sample=sample or "", operator=operator or "", notes=notes or "",
                           tags=[tags] if isinstance(tags, str) else list(tags or ()))

    def start_run(self, preset="payload-step", request_id=None, sample=None, operator=None, notes=None, tags=None,
                  **fields):
        """Starts a run: a preset with fields overridden (duration_s=4, change_time_s=2, ...).

        ``preset`` is a built-in one (payload-step, stationary-1, stationary-2, stationary-3) or
        an experiment preset kept on the gateway (its name, or ``presets/NAME``: see
        create_preset); the run records that preset's name and version. ``sample``,
        ``operator`` (default: your token's name), ``notes`` and ``tags`` are the run's notes
        (editable later with set_run_notes, searched by list_runs).

        >>> with lab.lease():
        ...     run = lab.start_run("payload-step", duration_s=1.0, change_time_s=0.5,
        ...                         sample="P-611 #3", tags=["demo"])
        ...     done = lab.wait(run)
        >>> done.summary.end == pb.RUN_END_COMPLETED, done.notes.sample
        (True, 'P-611 #3')
        """
        req = pb.StartRunRequest(notes=self._notes(sample, operator, notes, tags))
        if preset in _BUILTIN_PRESETS or preset is None:
            req.spec.CopyFrom(self._spec(preset, fields, "start_run"))
        else:
            req.preset = self._preset_name(preset)
            req.spec.CopyFrom(self._spec("", fields, "start_run"))
        return self._mutate("StartRun", req, request_id)

    def stop_run(self, run=None, request_id=None):
        """Stops the active run (or `run`, which must be it): the Run, with its summary when it
        arrived within 2 s (lab.wait for it otherwise).

        >>> with lab.lease():
        ...     r = lab.start_run("payload-step", duration_s=0)   # until stopped
        ...     _ = lab.stop_run(r)
        >>> lab.wait(r).summary.end == pb.RUN_END_STOPPED
        True
        """
        return self._mutate("StopRun", pb.StopRunRequest(name=self._run_name(run)), request_id)

    def abort(self, request_id=None):
        """The emergency stop: the DAC to safe_u now, an active run ends in fault (any operator,
        no lease needed). A CommandResult.

        >>> with lab.lease():
        ...     r = lab.start_run("payload-step", duration_s=0)   # until stopped
        >>> lab.abort().responder
        'mrac-loop'
        >>> pb.RunEnd.Name(lab.wait(r).summary.end)      # and the loop is in fault: clear_fault
        'RUN_END_ABORTED'
        """
        return self._mutate("Abort", pb.AbortRequest(), request_id)

    def clear_fault(self, request_id=None):
        """Fault -> inactive (operator, with the lease): a CommandResult.

        >>> with lab.lease():
        ...     lab.clear_fault().state == pb.NODE_STATE_INACTIVE
        True
        """
        return self._mutate("ClearFault", pb.ClearFaultRequest(), request_id)

    def set_payload(self, on, at_k=0, request_id=None):
        """The twin's payload on or off, now or at sample at_k of the run (operator, with the lease).

        >>> with lab.lease():
        ...     r = lab.start_run("payload-step", duration_s=0, no_payload_change=True)  # until stopped
        ...     while lab.status().counters.k == 0:   # under way
        ...         time.sleep(0.05)
        ...     lab.set_payload(True).accepted
        True
        """
        return self._mutate("SetPayload", pb.SetPayloadRequest(payload=on, at_k=at_k), request_id)

    def freeze(self, request_id=None):
        """Freezes the adaptation: theta_c stays where it is (operator, with the lease).

        >>> with lab.lease():
        ...     lab.freeze().responder
        'mrac-estimator'
        """
        return self._mutate("FreezeAdaptation", pb.FreezeAdaptationRequest(), request_id)

    def resume(self, request_id=None):
        """Resumes the adaptation (operator, with the lease).

        >>> with lab.lease():
        ...     lab.resume().responder
        'mrac-estimator'
        """
        return self._mutate("ResumeAdaptation", pb.ResumeAdaptationRequest(), request_id)

    def reset_estimator(self, request_id=None):
        """The estimator back to the run's initial estimate (operator, with the lease).

        >>> with lab.lease():
        ...     lab.reset_estimator().responder
        ...     lab.wait(lab.stop_run(r)).summary.end == pb.RUN_END_STOPPED
        'mrac-estimator'
        True
        """
        return self._mutate("ResetEstimator", pb.ResetEstimatorRequest(), request_id)

    def get_run(self, run=None):
        """A run: runs/{id}, its id, a Run, "runs/latest" (default: the active or the last one).

        >>> lab.get_run(done.run_id).summary.end == pb.RUN_END_COMPLETED
        True
        """
        return self._call("GetRun", pb.GetRunRequest(name=self._run_name(run) or "runs/current"))

    @staticmethod
    def _unix_ms(when, what):
        """A time as unix milliseconds: a datetime (naive: UTC), a date, ISO text, or unix seconds."""
        import datetime as dt
        if when is None:
            return 0
        if isinstance(when, str):
            try:
                when = dt.datetime.fromisoformat(when)
            except ValueError:
                raise ValueError("%s = %r is not an ISO date or time (2026-12-25, 2026-12-25T10:30)" % (what, when)) from None
        if isinstance(when, dt.datetime):
            if when.tzinfo is None:
                when = when.replace(tzinfo=dt.timezone.utc)
            return int(when.timestamp() * 1000)
        if isinstance(when, dt.date):
            return int(dt.datetime(when.year, when.month, when.day, tzinfo=dt.timezone.utc).timestamp() * 1000)
        if isinstance(when, (int, float)) and not isinstance(when, bool):
            return int(when * 1000)
        raise TypeError("%s: a datetime, a date, ISO text or unix seconds, not %r" % (what, when))

    def list_runs(self, page_size=100, since=None, until=None, preset=None, tags=(), sample=None, operator=None,
                  outcome=None, reference=None, text=None, limit=100):
        """The runs the gateway knows (its run book's too), newest first, filtered.

        ``since``/``until``: when they started (a datetime, a date, ISO text or unix seconds);
        ``preset``: started from that gateway preset; ``tags``: carrying all of these;
        ``sample``: its sample contains this (case-insensitive); ``operator``; ``outcome``:
        one or several of "completed", "stopped", "fault", "aborted", "lost", "active";
        ``reference``: "triangle", "sine", "raster", "move", "table", "excitation";
        ``text``: in its notes, sample or tags. Pages are fetched up to ``limit`` runs (None:
        every run the gateway's run book matches).

        >>> [r.run_id for r in lab.list_runs(tags=["demo"], outcome="completed", limit=5)] == [done.run_id]
        True
        """
        req = pb.ListRunsRequest(page_size=page_size, since_unix_ms=self._unix_ms(since, "since"),
                                 until_unix_ms=self._unix_ms(until, "until"),
                                 tags=[tags] if isinstance(tags, str) else list(tags),
                                 sample=sample or "", operator=operator or "", text=text or "")
        if preset:
            req.preset = self._preset_name(preset)
        for o in ([outcome] if isinstance(outcome, str) else list(outcome or ())):
            o = o.lower()
            if o == "active":
                req.outcome.append(pb.RUN_END_UNSPECIFIED)
            elif o in ("completed", "stopped", "fault", "aborted", "lost"):
                req.outcome.append(pb.RunEnd.Value("RUN_END_" + o.upper()))
            else:
                raise ValueError("outcome = %r is unknown (allowed: completed, stopped, fault, aborted, lost, active)" % o)
        if reference:
            req.reference = pb.Reference.Value("REFERENCE_" + reference.upper())
        out = []
        while True:
            page = self._call("ListRuns", req)
            out.extend(page.runs)
            if limit is not None and len(out) >= limit:
                return out[:limit]
            if not page.next_page_token:
                return out
            req.page_token = page.next_page_token

    def set_run_notes(self, run=None, sample=None, operator=None, notes=None, tags=None, add_tags=(), remove_tags=(),
                      request_id=None):
        """Edits a run's notes (operator role, no lease): the fields given replace the run's;
        ``add_tags``/``remove_tags`` change its tags. A new revision, kept by the gateway
        (across restarts) and published to the recorder. Returns the run.

        >>> list(lab.set_run_notes(done, notes="drift after 10 min", add_tags=["drift"]).notes.tags)
        ['demo', 'drift']
        """
        given = {"sample": sample, "operator": operator, "notes": notes, "tags": tags}
        mask = [k for k, v in given.items() if v is not None]
        if not mask and not add_tags and not remove_tags:
            raise ValueError("set_run_notes: nothing to set (sample, operator, notes, tags, add_tags, remove_tags)")
        req = pb.UpdateRunNotesRequest(name=self._run_name(run) or "runs/latest",
                                       notes=self._notes(sample, operator, notes, tags), update_mask=mask,
                                       add_tags=[add_tags] if isinstance(add_tags, str) else list(add_tags),
                                       remove_tags=[remove_tags] if isinstance(remove_tags, str) else list(remove_tags))
        return self._mutate("UpdateRunNotes", req, request_id)

    # ---------------------------------------------------------------- experiment presets
    @staticmethod
    def _preset_name(name):
        if hasattr(name, "name"):
            return name.name
        return name if str(name).startswith("presets/") else "presets/" + str(name)

    def create_preset(self, name, description="", base="payload-step", sample=None, tags=(), request_id=None,
                      **fields):
        """Keeps an experiment preset on the gateway (operator role): ``base`` (a built-in
        preset) with ``fields`` set, as start_run takes them; ``sample`` and ``tags`` are
        given to every run started from it. Version 1; update_preset makes the next.

        >>> p = lab.create_preset("tri-50hz", "Fig. 10 at 50 Hz", fr_hz=50.0, duration_s=2.0,
        ...                       change_time_s=1.0, tags=["fig10"])
        >>> p.name, p.version
        ('presets/tri-50hz', 1)
        """
        if str(name).startswith("presets/"):
            name = name[len("presets/"):]
        preset = pb.Preset(description=description, spec=self._spec(base, fields, "create_preset"),
                           notes=self._notes(sample=sample, tags=tags))
        return self._mutate("CreatePreset", pb.CreatePresetRequest(preset_id=name, preset=preset), request_id)

    def update_preset(self, name, description=None, sample=None, tags=None, replace=False, expected_version=0,
                      request_id=None, **fields):
        """The preset's next version: its latest with ``fields`` set over its spec (or, with
        ``replace=True``, a spec of these fields alone), ``description``, ``sample`` and ``tags``
        replaced where given. ``expected_version``: refused (LabError ABORTED) unless it is the
        latest (someone else's update in between).

        >>> lab.update_preset("tri-50hz", amplitude_um=3.0).version
        2
        """
        latest = self.get_preset(name)
        spec = self._spec("", fields, "update_preset")
        if not replace:
            merged = pb.RunSpec()
            merged.CopyFrom(latest.spec)
            merged.MergeFrom(spec)
            spec = merged
        notes = pb.RunNotes()
        notes.CopyFrom(latest.notes)
        if sample is not None:
            notes.sample = sample
        if tags is not None:
            del notes.tags[:]
            notes.tags.extend([tags] if isinstance(tags, str) else tags)
        preset = pb.Preset(name=latest.name, description=latest.description if description is None else description,
                           spec=spec, notes=notes)
        return self._mutate("UpdatePreset", pb.UpdatePresetRequest(preset=preset, expected_version=expected_version),
                            request_id)

    def get_preset(self, name, version=0):
        """A preset (version 0: its latest).

        >>> lab.get_preset("tri-50hz", version=1).spec.fr_hz
        50.0
        """
        return self._call("GetPreset", pb.GetPresetRequest(name=self._preset_name(name), version=version))

    def list_presets(self):
        """The gateway's presets by name, each its latest version.

        >>> [p.name for p in lab.list_presets()]
        ['presets/tri-50hz']
        """
        return list(self._call("ListPresets", pb.ListPresetsRequest()).presets)

    def delete_preset(self, name, request_id=None):
        """Deletes every version of a preset (operator role); the runs started from it keep its
        name, version and spec. Returns the number of versions deleted.

        >>> _ = lab.create_preset("scratch", fr_hz=20.0)
        >>> lab.delete_preset("scratch")
        1
        """
        return self._mutate("DeletePreset", pb.DeletePresetRequest(name=self._preset_name(name)), request_id).versions

    def wait(self, run=None, timeout=None, progress=None, poll_s=0.2, stall_s=None):
        """Waits until the run has its summary; progress(run_status) is called while it runs.
        timeout: seconds of wall time in all; stall_s: seconds without the run's time advancing
        (a stuck run, however slowly a busy machine runs a healthy one). TimeoutError for
        either.

        >>> with lab.lease():
        ...     run = lab.start_run("tri-50hz")      # a gateway preset: its version recorded
        ...     done = lab.wait(run, stall_s=60)
        >>> done.preset, done.preset_version, done.summary.samples
        ('presets/tri-50hz', 2, 80000)
        """
        name = self._run_name(run) or "runs/current"
        end = None if timeout is None else time.monotonic() + timeout
        last, stalled_at = None, None if stall_s is None else time.monotonic() + stall_s
        while True:
            r = self.get_run(name)
            if r.HasField("summary"):
                warn_missed(r.summary.missed_fraction, r.name)
                return r
            st = self.status() if (progress or stall_s is not None) else None
            if progress:
                progress(st)
            if stall_s is not None:
                now = (st.run_id, st.run_time_s)
                if now != last:
                    last, stalled_at = now, time.monotonic() + stall_s
                elif time.monotonic() > stalled_at:
                    raise TimeoutError("%s made no progress for %s s (run time %.3f s)" % (name, stall_s, st.run_time_s))
            if end is not None and time.monotonic() > end:
                raise TimeoutError("%s did not end within %s s" % (name, timeout))
            time.sleep(poll_s)

    # ---------------------------------------------------------------- live data
    def stream_samples(self, run=None, decimate=1, max_queue=0, axis="x"):
        """The raw stream: SampleBatch messages until the run ends (of `axis`: x, or y of a raster).

        >>> with lab.lease():
        ...     run = lab.start_run("payload-step", duration_s=0.2, no_payload_change=True)
        >>> batches = list(lab.stream_samples(run, decimate=40))
        >>> batches[-1].end_of_run, sum(len(b.r) for b in batches)
        (True, 200)
        """
        req = pb.StreamSamplesRequest(run=self._run_name(run), decimate=decimate, max_queue=max_queue,
                                      axis=self._axis(axis))
        try:
            for b in self.stub.StreamSamples(req, metadata=self._md):
                yield b
        except grpc.RpcError as e:
            raise LabError(e.code(), e.details(), "StreamSamples") from None

    SAMPLE_UNITS = {"k": "", "t_s": "s", "r": "um", "y_m": "um", "y": "um", "u": "V"}
    ESTIMATE_UNITS = {"k": "", "t_s": "s", "b0": "um/(s^2 V)", "a1": "1/s", "a0": "1/s^2", "normalised_error": ""}

    def _time_axis(self, out, run_id):
        """t_s = k / fs of the run (Run.fs), fs_hz, and the columns' units."""
        np = _numpy()
        try:
            fs = self.get_run(run_id).fs if run_id else 0.0
        except LabError:  # a run the gateway no longer keeps: the samples without a time axis
            fs = 0.0
        out["fs_hz"] = fs
        out["t_s"] = out["k"].astype(float) / fs if fs > 0 else np.full(len(out["k"]), np.nan)

    @staticmethod
    def _frame(out, units):
        """A pandas DataFrame indexed by t_s, its columns named with their units (r_um, u_V, ...)."""
        import pandas
        cols = {(c + "_" + u.replace("/", "_per_").replace("^", "").replace("(", "").replace(")", "").replace(" ", "_")
                 if u else c): out[c] for c, u in units.items() if c != "t_s"}
        return pandas.DataFrame(cols, index=pandas.Index(out["t_s"], name="t_s"))

    def iter_samples(self, run=None, decimate=1, axis="x", max_queue=0):
        """The samples of a run's axis as they arrive: SampleChunk namedtuples of numpy arrays
        (k, t_s, r, y_m, y, u), each batch's gap, and end_of_run with the summary last.

        >>> with lab.lease():
        ...     run = lab.start_run("payload-step", duration_s=0.2, no_payload_change=True)
        >>> chunks = []
        >>> for chunk in lab.iter_samples(run, decimate=40):   # as they come, while the run goes on
        ...     chunks.append(chunk)
        >>> sum(len(c.k) for c in chunks), chunks[-1].end_of_run, max(float(c.t_s.max()) for c in chunks if len(c.k))
        (200, True, 0.199)
        """
        np = _numpy()
        fs = None
        for b in self.stream_samples(run, decimate, max_queue=max_queue, axis=axis):
            if fs is None:
                try:
                    fs = self.get_run(b.run_id).fs
                except LabError:
                    fs = 0.0
            k = np.arange(len(b.r), dtype=np.uint64) * b.stride + b.first_k
            t = k.astype(float) / fs if fs else np.full(len(k), np.nan)
            yield SampleChunk(b.run_id, k, t, np.asarray(b.r, dtype=float), np.asarray(b.y_m, dtype=float),
                              np.asarray(b.y, dtype=float), np.asarray(b.u, dtype=float),
                              b.gap if b.HasField("gap") else None, b.end_of_run,
                              b.summary if b.end_of_run else None)
            if b.end_of_run:
                return

    def samples(self, run=None, decimate=1, axis="x", as_frame=False):
        """All samples of a run's axis (x, or y: a raster's slow axis) as numpy arrays k, t_s (s:
        k / the run's fs), r, y_m, y (um), u (V), plus 'fs_hz', 'units' (each column's),
        'gaps' (a list of Gap messages) and 'summary'. Blocks until the run ends. as_frame=True:
        a pandas DataFrame indexed by t_s instead (columns r_um, y_m_um, y_um, u_V, k).

        >>> with lab.lease():
        ...     run = lab.start_run("payload-step", duration_s=0.2, no_payload_change=True)
        >>> s = lab.samples(run, decimate=40)
        >>> len(s["k"]), s["units"]["y"], s["fs_hz"], s["summary"].end == pb.RUN_END_COMPLETED
        (200, 'um', 40000.0, True)
        >>> lab.samples(run, decimate=40, as_frame=True).columns.tolist()
        ['k', 'r_um', 'y_m_um', 'y_um', 'u_V']
        """
        np = _numpy()
        ks, cols, gaps, summary, run_id = [], {c: [] for c in ("r", "y_m", "y", "u")}, [], None, 0
        for b in self.stream_samples(run, decimate, axis=axis):
            run_id = run_id or b.run_id
            if b.HasField("gap"):
                gaps.append(b.gap)
            if len(b.r):
                ks.append(np.arange(len(b.r), dtype=np.uint64) * b.stride + b.first_k)
                for c in cols:
                    cols[c].append(np.asarray(getattr(b, c), dtype=float))
            if b.end_of_run:
                summary = b.summary
                break
        out = {"k": np.concatenate(ks) if ks else np.zeros(0, dtype=np.uint64)}
        for c, v in cols.items():
            out[c] = np.concatenate(v) if v else np.zeros(0)
        self._time_axis(out, run_id)
        out["units"] = dict(self.SAMPLE_UNITS)
        out["gaps"], out["summary"] = gaps, summary
        return self._frame(out, self.SAMPLE_UNITS) if as_frame else out

    # ---------------------------------------------------------------- scans
    def start_scan(self, line_rate_hz=50.0, range_um=6.0, lines=256, pixels=256, frames=1, turnaround=0.1,
                   slow_range_um=None, slow="staircase", preset="stationary-1", request_id=None, **fields):
        """Starts a raster scan of the two-axis stage: a run with reference raster (x fast at
        line_rate_hz over range_um peak to peak, y slow over slow_range_um, default range_um),
        other run fields as start_run's. Returns the Run.

        >>> with lab.lease():
        ...     scan = lab.start_scan(line_rate_hz=100, range_um=2, lines=4, pixels=16)
        ...     lines = [line.line for line in lab.stream_scan_lines(scan)]
        >>> lines
        [0, 1, 2, 3]
        """
        return self.start_run(preset, request_id=request_id, reference="raster", fr_hz=line_rate_hz,
                              amplitude_um=0.5 * range_um, lines=lines, pixels=pixels, frames=frames,
                              turnaround=turnaround, slow_range_um=range_um if slow_range_um is None else slow_range_um,
                              slow=slow, **fields)

    def get_scan(self, run=None, lines=False, from_line=0, frame=None):
        """A scan's progress (lines_done of lines_total, time_left_s), its completed frames'
        figures and, with lines=True, its lines (pixels of each row).

        >>> g = lab.get_scan(scan)
        >>> g.lines_done, g.lines_total, g.end
        (4, 4, 'completed')
        """
        req = pb.GetScanRequest(run=self._run_name(run) or "runs/current", lines=lines, from_line=from_line)
        if frame is not None:
            req.frame = frame
        return self._call("GetScan", req)

    def stream_scan_lines(self, run=None, from_line=0):
        """The scan's lines as they complete (ScanLine messages), until the run ends (from the
        first kept, when it is already over).

        >>> [(line.row, len(line.trace_meas)) for line in lab.stream_scan_lines(scan)][:2]
        [(0, 16), (1, 16)]
        """
        req = pb.StreamScanLinesRequest(run=self._run_name(run) or "runs/current", from_line=from_line)
        try:
            for line in self.stub.StreamScanLines(req, metadata=self._md):
                yield line
        except grpc.RpcError as e:
            raise LabError(e.code(), e.details(), "StreamScanLines") from None

    def scan(self, line_rate_hz=50.0, range_um=6.0, lines=256, pixels=256, frames=1, timeout=None, progress=None,
             **fields):
        """Runs a raster scan and returns it when it ends:
        {"run": Run, "x_um": pixel centres, "y_um": row centres, "frames": [{"frame": n,
        "trace_cmd", "retrace_cmd", "trace_meas", "retrace_meas": (lines x pixels) arrays of
        height in um (NaN: empty), "figures": dict of the frame's figures}], "lines": [dict of
        each line's figures]}. progress(line) is called with each ScanLine as it completes.

        >>> with lab.lease():
        ...     s = lab.scan(line_rate_hz=100, range_um=2, lines=8, pixels=32)
        >>> s["frames"][0]["trace_meas"].shape, s["end"], len(s["lines"])
        ((8, 32), 'completed', 8)
        """
        np = _numpy()
        run = self.start_scan(line_rate_hz=line_rate_hz, range_um=range_um, lines=lines, pixels=pixels, frames=frames,
                              **fields)
        if progress:
            for line in self.stream_scan_lines(run):
                progress(line)
        done = self.wait(run, timeout=timeout)
        sc = self.get_scan(run, lines=True)
        images = {}
        for f in range(sc.frames):
            images[f] = {k: np.full((sc.lines_per_frame, sc.pixels), np.nan)
                         for k in ("trace_cmd", "retrace_cmd", "trace_meas", "retrace_meas")}
        per_line = []
        for line in sc.lines:
            img = images[line.frame]
            for k in img:
                img[k][line.row, :] = np.asarray(getattr(line, k), dtype=float)
            per_line.append({"line": line.line, "frame": line.frame, "row": line.row, "rms_err_um": line.rms_err_um,
                             "max_err_um": line.max_err_um, "rms_err_pct": line.rms_err_pct,
                             "settle_s": line.settle_s, "settled": line.settled})
        figures = {f.frame: {fd.name: getattr(f, fd.name) for fd in f.DESCRIPTOR.fields} for f in sc.frames_done}
        frames_out = [dict(frame=f, figures=figures.get(f), **images[f]) for f in sorted(images)]
        return {"run": done, "x_um": np.asarray(sc.x_um), "y_um": np.asarray(sc.y_um), "frames": frames_out,
                "lines": per_line, "end": sc.end, "reason": sc.reason}

    # ---------------------------------------------------------------- waveform tables
    def upload_waveform(self, points_um, request_id=None):
        """Uploads a waveform table (1 to 262 144 points, um) to the stage's services; returns the
        Waveform (its id names it in a table run; the same points, the same id).

        >>> with lab.lease():
        ...     w = lab.upload_waveform([0.0, 0.5, 1.0, 0.5])
        >>> w.points, w.max_um, w.name == "waveforms/%d" % w.id
        (4, 1.0, True)
        """
        pts = [float(v) for v in points_um]
        return self._mutate("UploadWaveform", pb.UploadWaveformRequest(points_um=pts), request_id)

    def play_tables(self, x=None, y=None, divider=1, repeats=1, interpolate=False, hold_s=None, timeout=None,
                    preset="stationary-1", z=None, **fields):
        """Plays waveform tables on the stage (a run of reference table) and returns when it ends:
        {"run": Run, "x": samples of axis x, "y": of axis y} (lab.samples of each), and "z" when a
        table is given for z (a stage of 3 axes: the configuration's stage.axes). x, y, z: a
        Waveform, its id, or a sequence of points (uploaded first); None: the axis holds at 0.

        >>> with lab.lease():
        ...     t = lab.play_tables(x=w, divider=400, repeats=5)
        >>> float(t["x"]["r"].max()), float(abs(t["y"]["r"]).max()), t["run"].summary.end == pb.RUN_END_COMPLETED
        (1.0, 0.0, True)
        """
        def table_id(t):
            if t is None:
                return 0
            if hasattr(t, "id"):
                return t.id
            if isinstance(t, int):
                return t
            return self.upload_waveform(t).id
        if hold_s is not None:
            fields["hold_s"] = hold_s
        if z is not None:
            fields["table_z"] = table_id(z)
        run = self.start_run(preset, reference="table", table_x=table_id(x), table_y=table_id(y),
                             table_divider=divider, table_repeats=repeats, table_interpolate=interpolate, **fields)
        out = {"x": self.samples(run, axis="x"), "y": self.samples(run, axis="y")}
        if z is not None:
            out["z"] = self.samples(run, axis="z")
        out["run"] = self.wait(run, timeout=timeout)
        return out

    # ---------------------------------------------------------------- moves
    def move(self, axis="x", distance_um=1.0, step=False, velocity_um_s=None, acceleration_um_s2=None,
             jerk_um_s3=None, hold_s=None, settle_band_pct=None, timeout=None, preset="stationary-1", **fields):
        """Moves one axis of the stage (x, y, or z on a stage of 3 axes) from 0 by distance_um (a
        jerk-limited profile under the bounds given, or a step), the others holding at 0, and returns when the
        run ends: {"run": Run, "settle_ms": {"stage", "reference_model", "reference"} (NaN: not
        within the hold), "samples": lab.samples(run, axis=axis) of the moved axis}.

        >>> with lab.lease():
        ...     m = lab.move("y", 1.0, step=True)
        >>> m["run"].summary.end == pb.RUN_END_COMPLETED, 0 < m["settle_ms"]["stage"] < 30
        (True, True)
        """
        given = dict(velocity_um_s=velocity_um_s, acceleration_um_s2=acceleration_um_s2, jerk_um_s3=jerk_um_s3,
                     hold_s=hold_s, settle_band_pct=settle_band_pct)
        fields.update({k: v for k, v in given.items() if v is not None})
        run = self.start_run(preset, reference="move", move_axis=axis, distance_um=distance_um, step=step, **fields)
        samples = self.samples(run, axis=axis)
        done = self.wait(run, timeout=timeout)
        m = done.summary.move
        return {"run": done, "samples": samples,
                "settle_ms": {"stage": m.stage_ms, "reference_model": m.reference_model_ms, "reference": m.reference_ms}}

    def identify(self, excitation="multisine", amplitude=None, closed_loop=False, payload=False, f_lo_hz=20.0,
                 f_hi_hz=2000.0, period=8192, periods=16, settle_periods=1, lines=60, cycles=40, settle_s=0.1,
                 modes=2, fit_fc=False, timeout=None, progress=None, **fields):
        """Measures the stage (operator, with the lease): an identification run — the excitation
        in open loop at the DAC (amplitude in V, default 2) or closed loop as the reference (um,
        default 0.2) — then its response and the fit of eq. (1). Returns an Identification.

        >>> with lab.lease():
        ...     m = lab.identify("multisine", amplitude=2.0, periods=4)
        >>> [bool(abs(x / t - 1) < 0.02) for x, t in zip(m.plant, (2.33e6, 131.0, 21.9e6))]  # Table I
        [True, True, True]
        >>> lab.design(*m.plant, fc=1100, fm=900).satisfied
        True
        """
        if amplitude is None:
            amplitude = 0.2 if closed_loop else 2.0
        run = self.start_run("stationary-1", reference="excitation", excitation=excitation, open_loop=not closed_loop,
                             excitation_amplitude=amplitude, f_lo_hz=f_lo_hz, f_hi_hz=f_hi_hz, excitation_period=period,
                             excitation_periods=periods, excitation_settle_periods=settle_periods,
                             excitation_lines=lines, excitation_cycles=cycles, excitation_settle_s=settle_s,
                             payload_at_start=payload, no_payload_change=True, adapt=False, **fields)
        done = self.wait(run, timeout=timeout, progress=progress)
        if done.summary.end != pb.RUN_END_COMPLETED:
            raise LabError(grpc.StatusCode.ABORTED, "%s ended %s: %s" % (done.name, pb.RunEnd.Name(done.summary.end),
                                                                        done.summary.reason), "identify")
        return self.get_identification(done, modes=modes, fit_fc=fit_fc)

    def get_identification(self, run=None, modes=2, fit_fc=False, fit_lo_hz=0.0, fit_hi_hz=0.0):
        """The response and fit of a completed identification run (runs/latest by default): an
        Identification, here fitted again with other choices.

        >>> again = lab.get_identification(m.run, modes=0)
        >>> again.run == m.run, bool(abs(again.b0.value / m.b0.value - 1) < 0.01)
        (True, True)
        """
        req = pb.GetIdentificationRequest(run=self._run_name(run) or "runs/latest", modes=modes, fit_fc=fit_fc,
                                          fit_lo_hz=fit_lo_hz, fit_hi_hz=fit_hi_hz)
        return Identification(self._call("GetIdentification", req))

    def gain_sweep(self, amplitudes_v, f_hz=10.0, cycles=10, settle_s=1.0, timeout=None):
        """Fig. 4 (operator, with the lease): an open-loop sine of f_hz at each amplitude (V at the
        DAC, ascending), a run each, and the gain |Y/U| there; a list of GainPoint, the change
        against the first amplitude.

        >>> with lab.lease():
        ...     pts = lab.gain_sweep([0.1, 10.0], cycles=4, settle_s=0.2)
        >>> len(pts), pts[0].relative_change, bool(pts[1].relative_change > 0.05)   # hysteresis: Fig. 4
        (2, 0.0, True)
        """
        amplitudes_v = [float(a) for a in amplitudes_v]
        if len(amplitudes_v) < 2 or any(b <= a for a, b in zip(amplitudes_v, amplitudes_v[1:])) or amplitudes_v[0] <= 0:
            raise ValueError("gain_sweep: at least two amplitudes > 0, ascending (V): %r" % (amplitudes_v,))
        got = []
        for a in amplitudes_v:
            run = self.start_run("stationary-1", reference="excitation", excitation="sine", open_loop=True,
                                 excitation_amplitude=a, f_lo_hz=f_hz, f_hi_hz=f_hz * (1.0 + 1e-9), excitation_lines=1,
                                 excitation_cycles=cycles, excitation_settle_s=settle_s, no_payload_change=True, adapt=False)
            done = self.wait(run, timeout=timeout)
            if done.summary.end != pb.RUN_END_COMPLETED:
                raise LabError(grpc.StatusCode.ABORTED, "%s ended %s: %s" % (done.name, pb.RunEnd.Name(done.summary.end),
                                                                            done.summary.reason), "gain_sweep")
            m = self._call("GetIdentification", pb.GetIdentificationRequest(run=done.name, response_only=True))
            got.append((a, abs(complex(m.re[0], m.im[0])), m.coherence[0], done.name))
        g0 = got[0][1]
        return [GainPoint(a, g, g / g0 - 1.0, c, r) for a, g, c, r in got]

    def stream_estimates(self, run=None, max_queue=0, axis="x"):
        """The raw stream: EstimateEvent messages until the run ends (each axis has its estimator).

        >>> with lab.lease():
        ...     run = lab.start_run("payload-step", duration_s=0.2, no_payload_change=True)
        >>> events = list(lab.stream_estimates(run))
        >>> events[-1].end_of_run, any(e.HasField("estimate") for e in events)
        (True, True)
        """
        req = pb.StreamEstimatesRequest(run=self._run_name(run), max_queue=max_queue, axis=self._axis(axis))
        try:
            for e in self.stub.StreamEstimates(req, metadata=self._md):
                yield e
        except grpc.RpcError as e:
            raise LabError(e.code(), e.details(), "StreamEstimates") from None

    def iter_estimates(self, run=None, axis="x", max_queue=0):
        """The estimates of a run's axis as they are published: EstimateRow namedtuples (k, t_s,
        b0, a1, a0, normalised_error, adapting), until the run ends.

        >>> with lab.lease():
        ...     run = lab.start_run("payload-step", duration_s=0.2, no_payload_change=True)
        >>> rows = list(lab.iter_estimates(run))
        >>> bool(rows[-1].b0 > 0), bool(rows[-1].t_s == rows[-1].k / 40000.0)
        (True, True)
        """
        fs = None
        for e in self.stream_estimates(run, max_queue=max_queue, axis=axis):
            if e.HasField("estimate"):
                if fs is None:
                    try:
                        fs = self.get_run(e.run_id).fs
                    except LabError:
                        fs = 0.0
                x = e.estimate
                yield EstimateRow(e.run_id, x.k, x.k / fs if fs else float("nan"), x.b0, x.a1, x.a0,
                                  x.normalised_error, x.adapting)
            if e.end_of_run:
                return

    def estimates(self, run=None, axis="x", as_frame=False):
        """The estimates of a run's axis as numpy arrays k, t_s (s), b0, a1, a0, normalised_error,
        and the theta_c updates as theta_valid_from, theta_sequence; 'fs_hz', 'units', 'gaps'.
        Blocks until the run ends. as_frame=True: a pandas DataFrame of the estimates indexed by t_s.

        >>> with lab.lease():
        ...     run = lab.start_run("payload-step", duration_s=0.2, no_payload_change=True)
        >>> e = lab.estimates(run)
        >>> e["units"]["b0"], bool(e["b0"][-1] > 0), e["fs_hz"]
        ('um/(s^2 V)', True, 40000.0)
        """
        np = _numpy()
        k, b0, a1, a0, ne, tv, ts, gaps, run_id = [], [], [], [], [], [], [], [], 0
        for e in self.stream_estimates(run, axis=axis):
            run_id = run_id or e.run_id
            if e.HasField("gap"):
                gaps.append(e.gap)
            if e.HasField("estimate"):
                x = e.estimate
                k.append(x.k), b0.append(x.b0), a1.append(x.a1), a0.append(x.a0), ne.append(x.normalised_error)
            elif e.HasField("theta"):
                tv.append(e.theta.valid_from), ts.append(e.theta.sequence)
            if e.end_of_run:
                break
        out = {"k": np.array(k, dtype=np.uint64), "b0": np.array(b0), "a1": np.array(a1), "a0": np.array(a0),
               "normalised_error": np.array(ne), "theta_valid_from": np.array(tv, dtype=np.uint64),
               "theta_sequence": np.array(ts, dtype=np.uint64), "gaps": gaps, "units": dict(self.ESTIMATE_UNITS)}
        self._time_axis(out, run_id)
        return self._frame(out, self.ESTIMATE_UNITS) if as_frame else out

    # ---------------------------------------------------------------- recordings
    @staticmethod
    def _recording_name(rec):
        name = rec.name if hasattr(rec, "name") else str(rec)
        return name if name.startswith("recordings/") else "recordings/" + name

    def start_recording(self, label="", request_id=None):
        """Starts a manual recording (mrac-recorder; operator, with the lease): a Recording.

        >>> with lab.lease():
        ...     rec = lab.start_recording("docs")
        >>> rec.label, rec.mode, rec.recording
        ('docs', 'manual', True)
        """
        return self._mutate("StartRecording", pb.StartRecordingRequest(label=label), request_id)

    def stop_recording(self, label="", request_id=None):
        """Stops the manual recording of `label` ("": every one): StopRecordingResponse (reason, names).

        >>> with lab.lease():
        ...     list(lab.stop_recording("docs").names) == [rec.name]
        True
        """
        return self._mutate("StopRecording", pb.StopRecordingRequest(label=label), request_id)

    def recordings(self, page_size=1000):
        """Every recording of the gateway's --recordings directory, newest first (Recording messages).

        >>> rec.name in [r.name for r in lab.recordings()]
        True
        """
        out, token = [], ""
        while True:
            r = self._call("ListRecordings", pb.ListRecordingsRequest(page_size=page_size, page_token=token),
                           timeout=max(self.timeout, 60))
            out.extend(r.recordings)
            token = r.next_page_token
            if not token:
                return out

    def get_recording(self, name):
        """A recording by name (recordings/{file}, the file name, or a Recording).

        >>> r = lab.get_recording(rec.file_name)
        >>> r.name == rec.name, r.complete, r.size_bytes > 0
        (True, True, True)
        """
        return self._call("GetRecording", pb.GetRecordingRequest(name=self._recording_name(name)))

    def recorder_status(self):
        """mrac-recorder's latest status (what it writes, counts, errors).

        >>> lab.recorder_status().lost
        0
        """
        return self._call("GetRecorderStatus", pb.GetRecorderStatusRequest())

    def stream_recording(self, name, offset=0):
        """The raw download: RecordingChunk messages from `offset` to the end.

        >>> chunks = list(lab.stream_recording(rec, offset=0))
        >>> chunks[-1].last, sum(len(c.data) for c in chunks) == lab.get_recording(rec).size_bytes
        (True, True)
        """
        req = pb.DownloadRecordingRequest(name=self._recording_name(name), offset=offset)
        try:
            for c in self.stub.DownloadRecording(req, metadata=self._md):
                yield c
        except grpc.RpcError as e:
            raise LabError(e.code(), e.details(), "DownloadRecording") from None

    def download_recording(self, name, path=None, resume=False):
        """Downloads a recording to `path` (default: its file name here) through `path`.part,
        renamed once complete (size checked); resume=True continues a `path`.part left by an
        interrupted download. Returns the bytes written by this call.

        >>> path = os.path.join(tmp, "docs.mcap")
        >>> lab.download_recording(rec, path) == os.path.getsize(path) == lab.get_recording(rec).size_bytes
        True
        """
        name = self._recording_name(name)
        path = path or name[len("recordings/"):]
        part = path + ".part"
        offset = os.path.getsize(part) if resume and os.path.exists(part) else 0
        written, total, last = 0, None, False
        with open(part, "ab" if offset else "wb") as f:
            for c in self.stream_recording(name, offset):
                if total is None:
                    total = c.total_size
                if c.offset != offset + written or c.total_size != total:
                    raise LabError(grpc.StatusCode.DATA_LOSS, "chunk at offset %d where %d was expected"
                                   % (c.offset, offset + written), "DownloadRecording")
                f.write(c.data)
                written += len(c.data)
                if c.last:
                    last = True
                    break
        size = os.path.getsize(part)
        if not last or size != total:
            raise LabError(grpc.StatusCode.DATA_LOSS, "%d bytes of %s received: %s kept for resume=True"
                           % (size, total, part), "DownloadRecording")
        os.replace(part, path)
        return written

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
