"""Lab's calls for the two-axis stage's runs: raster scans, waveform tables, moves, and
measuring the stage (identification, Fig. 4's sweep). A mixin of Lab (client.py), which has
the plumbing (_call, _mutate, start_run, wait, samples)."""
import grpc

from .errors import LabError
from .results import GainPoint, Identification, _numpy
from .stubs import pb


class StageCalls:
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
