"""The Lab client (see the package docstring): the connection and its plumbing, status,
configuration and design, runs, the run book (notes, presets, search) and the live data; the
stage's runs (_stage.py), the recordings (_recordings.py) and the lease (_lease.py) are its
mixins; errors.py, results.py and stubs.py what they share."""
import json
import os
import time
import uuid

import grpc

from ._lease import LeaseCalls
from ._recordings import RecordingCalls
from ._stage import StageCalls
# (Re-exported: nanomrac_lab.client's names as they were before the split.)
from .errors import LabError, MissedPeriodsWarning, WARN_MISSED_FRACTION, warn_missed  # noqa: F401
from .results import (Applied, Design, Estimate, EstimateRow, GainPoint, Identification, Mode, Peak,  # noqa: F401
                      Plant, Robustness, SampleChunk, Validation, _numpy)
from .stubs import health_pb2, health_pb2_grpc, load_stubs, pb, pb_grpc  # noqa: F401


def _read(path):
    with open(path, "rb") as f:
        return f.read()


_BUILTIN_PRESETS = {"payload-step", "stationary-1", "stationary-2", "stationary-3"}
_RUN_FIELDS = {"reference", "amplitude_um", "fr_hz", "duration_s", "payload_at_start", "change_time_s",
               "no_payload_change", "adapt", "initial_estimate_scale", "initial_estimate", "clock",
               "lines", "pixels", "frames", "turnaround", "slow_range_um", "slow",
               "move_axis", "distance_um", "velocity_um_s", "acceleration_um_s2", "jerk_um_s3", "step", "hold_s",
               "settle_band_pct", "table_x", "table_y", "table_z", "table_divider", "table_repeats", "table_interpolate",
               "excitation", "open_loop", "excitation_amplitude", "excitation_offset", "f_lo_hz", "f_hi_hz",
               "excitation_period", "excitation_periods", "excitation_settle_periods", "excitation_lines",
               "excitation_cycles", "excitation_settle_s", "excitation_seed"}




class Lab(StageCalls, RecordingCalls, LeaseCalls):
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
        nanomrac_lab.errors.LabError: ValidateConfig: INVALID_ARGUMENT: ...design.fc...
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
