"""mrac-gateway end to end: real processes on loopback (tests/gateway/stack.py).

Run by ctest per class (EndToEnd, Security, BadInput, Faults, Streams, Recordings, Abuse); each
class starts its own stack on its own DDS domain and stops it."""
import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
import unittest

import grpc

from stack import BIN, Stack, offline, CpuLoad, Lab, LabError, wait_for  # noqa: F401

pb = Lab.__init__.__globals__["pb"]
reflection_pb2 = __import__("nanomrac_std.reflection.v1alpha.reflection_pb2", fromlist=["x"])
reflection_pb2_grpc = __import__("nanomrac_std.reflection.v1alpha.reflection_pb2_grpc", fromlist=["x"])


def code_of(fn):
    try:
        fn()
    except LabError as e:
        return e.code, e.details
    except grpc.RpcError as e:
        return e.code(), e.details()
    return grpc.StatusCode.OK, ""


class StackCase(unittest.TestCase):
    recorder = True  # the stack records (mrac-recorder): what a lab runs
    gateway_args = ()

    @classmethod
    def setUpClass(cls):
        cls.stack = Stack()
        try:
            cls.stack.up(recorder=cls.recorder, gateway_args=cls.gateway_args)
        except BaseException:
            cls.stack.close()
            raise
        cls.admin = cls.stack.lab("admin")

    @classmethod
    def tearDownClass(cls):
        cls.stack.close()

    def release_all(self):
        self.admin.break_lease("test cleanup")


class EndToEnd(StackCase):

    def test_python_client_runs_the_payload_change_experiment_as_offline(self):
        ref = offline(self.stack.config, self.stack.env)
        lab = self.stack.lab("admin")  # configuration is the admin's
        with lab.lease(ttl_s=20):
            applied = lab.apply(self.stack.config)
            self.assertTrue(applied.result.accepted)
            self.assertGreater(applied.applied.config_id, 0)
            # The spec of the file's experiment section, as the user's YAML says it.
            exp = lab.validate(self.stack.config).experiment
            self.assertEqual(exp.duration_s, 1.0)
            got = {}
            threads = [threading.Thread(target=lambda: got.__setitem__("s", lab.samples())),
                       threading.Thread(target=lambda: got.__setitem__("e", lab.estimates()))]
            for t in threads:
                t.start()
            # No pause: a stream of "the active run, else the next" that reaches the gateway
            # after the run began gets it from the start out of the gateway's history (12 s).
            run = lab.start_run("payload-step", duration_s=1, change_time_s=0.5)
            # Bounded by progress (a loaded machine runs lockstep slowly), then the streams,
            # which end with the run.
            done = lab.wait(run, stall_s=60)
            for t in threads:
                t.join(60)
        s, e = got["s"], got["e"]
        self.assertEqual(done.summary.end, pb.RUN_END_COMPLETED)
        t = ref["tracking"]
        self.assertEqual(done.summary.rmse_um, t["rmse_um"])
        self.assertEqual(done.summary.max_err_um, t["max_err_um"])
        f = ref["estimates"]["final"]
        self.assertEqual((e["b0"][-1], e["a1"][-1], e["a0"][-1]), (f["b0"], f["a1"], f["a0"]))
        self.assertEqual(done.summary.final_estimate.b0, f["b0"])
        # Every sample of the run, in order, no gap.
        self.assertEqual(len(s["k"]), 40000)
        self.assertEqual(list(s["k"][:3]), [0, 1, 2])
        self.assertEqual(int(s["k"][-1]), 39999)
        self.assertEqual(s["gaps"], [])
        self.assertEqual(e["gaps"], [])
        # The tracking error from the streamed samples agrees with the loop's figure.
        import numpy as np
        last = s["k"] >= len(s["k"]) - 40000  # the loop's final window: the run's last second
        rmse = float(np.sqrt(np.mean((s["y"][last] - s["y_m"][last]) ** 2)))
        self.assertAlmostEqual(rmse, t["rmse_um"], delta=0.02 * t["rmse_um"])

    def test_mrac_lab_runs_the_payload_change_experiment_as_offline(self):
        ref = offline(self.stack.config, self.stack.env)
        st = self.stack
        lease = st.mrac("lease", "acquire", "--ttl", "60", who="op2")
        self.assertEqual(lease.returncode, 0, lease.stderr)
        try:
            r = st.mrac("config", "apply", st.config, who="admin")
            self.assertEqual(r.returncode, 4, r.stderr)  # admin without the lease: refused
            self.assertIn("held by 'op2'", r.stderr)
            r = st.mrac("--json", "run", "start", "--config", st.config, "--wait", who="op2")
            self.assertEqual(r.returncode, 0, r.stderr)
            run = json.loads(r.stdout)
            self.assertEqual(run["summary"]["end"], "RUN_END_COMPLETED")
            self.assertEqual(run["summary"]["rmse_um"], ref["tracking"]["rmse_um"])
            self.assertEqual(run["summary"]["final_estimate"]["b0"], ref["estimates"]["final"]["b0"])
            self.assertEqual(run["summary"]["final_estimate"]["a0"], ref["estimates"]["final"]["a0"])
            csv = st.path("samples.csv")
            r = st.mrac("samples", "runs/current", "--csv", csv, "--decimate", "40", who="viewer")
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertIn("samples: 1000 written", r.stdout)
            self.assertIn("gaps 0", r.stdout)
            self.assertEqual(run["fs"], 40000)
            self.assert_times(csv, run["fs"])
            r = st.mrac("run", "list", who="viewer")
            self.assertIn(run["name"], r.stdout)
            r = st.mrac("run", "show", run["name"], "--json", who="viewer")  # global flags after the subcommand
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertEqual(json.loads(r.stdout)["summary"]["rmse_um"], ref["tracking"]["rmse_um"])
            r = st.mrac("watch", "--count", "2", "--period-ms", "100", who="viewer")
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertEqual(r.stdout.count("stage    inactive"), 2)
        finally:
            st.mrac("lease", "release", lease.stdout.strip(), who="op2")

    def assert_times(self, csv, fs):
        with open(csv) as f:
            rows = [line.split(",") for line in f.read().split("\n")[1:] if line]
        self.assertGreater(len(rows), 10)
        for row in rows[:: max(1, len(rows) // 50)]:
            self.assertEqual(float(row[1]), int(row[0]) / fs, row)

    def test_csv_times_are_the_runs_own_rate(self):
        # A run at fs = 20 kHz: the CSV's t = k / fs is the run's rate, not 40 kHz.
        st = self.stack
        cfg = st.path("fs20k.yaml")
        with open(cfg, "w") as f:
            f.write("experiment: {name: payload-step, duration: 0.5, change_time: 0.25}\n"
                    "design: {fs: 20000}\nestimator: {map_every: 20, theta_delay: 400}\n"
                    "twin: {mode: twin, seed: 1}\nloop: {clock: lockstep, daq: twin, estimator_timeout_ms: 10000}\n")
        lease = st.mrac("lease", "acquire", "--ttl", "60", who="admin")
        self.assertEqual(lease.returncode, 0, lease.stderr)
        try:
            r = st.mrac("config", "apply", cfg, who="admin")
            self.assertEqual(r.returncode, 0, r.stderr)
            r = st.mrac("--json", "run", "start", "--config", cfg, "--wait", who="admin")
            self.assertEqual(r.returncode, 0, r.stderr)
            run = json.loads(r.stdout)
            self.assertEqual(run["fs"], 20000)
            csv = st.path("samples20k.csv")
            r = st.mrac("samples", run["name"], "--csv", csv, "--decimate", "20", who="viewer")
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assert_times(csv, 20000)
            r = st.mrac("estimates", run["name"], "--csv", st.path("est20k.csv"), who="viewer")
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assert_times(st.path("est20k.csv"), 20000)
            r = st.mrac("config", "apply", st.config, who="admin")  # the class's configuration again
            self.assertEqual(r.returncode, 0, r.stderr)
        finally:
            st.mrac("lease", "release", lease.stdout.strip(), who="admin")

    def test_the_python_example_plots_fig_10(self):
        st = self.stack
        env = dict(st.env, NANOMRAC_SERVER=st.server, NANOMRAC_CA=st.path("pki", "ca.pem"),
                   NANOMRAC_TOKEN_FILE=st.path("tokens", "admin.token"))
        png = st.path("fig10.png")
        ex = os.path.join(os.environ.get("NANOMRAC_SOURCE_DIR", "../.."), "clients", "python", "examples",
                          "payload_step.py")
        r = subprocess.run(["/usr/bin/python3", ex, "--config", st.config, "--duration", "1.5", "--change-time", "0.75",
                            "--out", png], env=env, capture_output=True, text=True, timeout=300)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn(": completed;", r.stdout)
        self.assertGreater(os.path.getsize(png), 10000)

    def test_design_numbers_equal_mrac_design(self):
        r = subprocess.run([os.path.join(BIN, "mrac"), "design", "--json", "--fc", "1200", "--fm", "800"],
                           capture_output=True, text=True, check=True)
        want = json.loads(r.stdout)
        d = self.stack.lab("viewer").design(fc=1200, fm=800, bode_points=50)
        self.assertEqual(d.s_bandwidth_hz, want["sensitivity"]["bandwidth_hz"])
        self.assertEqual(d.s_peak.value, want["sensitivity"]["peak"])
        self.assertEqual(d.s_peak.f_hz, want["sensitivity"]["peak_hz"])
        self.assertEqual(d.t_bandwidth_hz, want["complementary"]["bandwidth_hz"])
        self.assertEqual(d.stable, want["stable"])
        self.assertEqual(d.robustness.margin, want["robustness"]["margin"])
        self.assertEqual(list(d.theta.theta1), want["theta1"])
        self.assertEqual(d.theta.c0, want["c0"])
        self.assertEqual(len(d.bode), 50)
        # validate: the configuration's tuning, same numbers as mrac design of it
        v = self.stack.lab("viewer").validate({"design": {"fc": 1200, "fm": 800}})
        self.assertEqual(v.design.s_peak.value, want["sensitivity"]["peak"])
        self.assertEqual(v.effective.design.fc, 1200)

    def test_grid_search_chooses_table_ii(self):
        lab = self.stack.lab("viewer")
        req = pb.SearchDesignGridRequest(fm=pb.GridAxis(lo_hz=800, hi_hz=1000, step_hz=100),
                                         fc=pb.GridAxis(lo_hz=1000, hi_hz=1200, step_hz=100))
        r = lab._call("SearchDesignGrid", req, timeout=120)
        self.assertEqual(r.evaluated, 9)
        self.assertEqual((r.choice.fm_hz, r.choice.fl_hz, r.choice.fc_hz), (900, 900, 1100))

    def test_reflection_lists_and_describes_the_services(self):
        with open(self.stack.path("pki", "ca.pem"), "rb") as f:
            ch = grpc.secure_channel(self.stack.server, grpc.ssl_channel_credentials(f.read()))
        stub = reflection_pb2_grpc.ServerReflectionStub(ch)
        reqs = [reflection_pb2.ServerReflectionRequest(list_services=""),
                reflection_pb2.ServerReflectionRequest(file_containing_symbol="nanomrac.lab.v1.Lab")]
        resps = list(stub.ServerReflectionInfo(iter(reqs), timeout=10))
        names = {s.name for s in resps[0].list_services_response.service}
        self.assertIn("nanomrac.lab.v1.Lab", names)
        self.assertIn("grpc.health.v1.Health", names)
        from google.protobuf import descriptor_pb2
        fd = descriptor_pb2.FileDescriptorProto.FromString(resps[1].file_descriptor_response.file_descriptor_proto[0])
        self.assertEqual(fd.name, "nanomrac/lab/v1/lab.proto")
        self.assertIn("StartRun", [m.name for m in fd.service[0].method])
        ch.close()

    def test_a_repeated_request_id_is_executed_once(self):
        lab = self.stack.lab("op1")
        with lab.lease():
            before = len(lab.list_runs())
            a = lab.start_run("payload-step", duration_s=0.5, request_id="same-id-1")
            b = lab.start_run("payload-step", duration_s=0.5, request_id="same-id-1")
            self.assertEqual(a.run_id, b.run_id)
            lab.wait(a, stall_s=60)
            self.assertEqual(len(lab.list_runs()), before + 1)


class Security(StackCase):

    def raw(self, md, method="GetStatus", req=None):
        stub = self.admin.stub
        return code_of(lambda: getattr(stub, method)(req or pb.GetStatusRequest(), metadata=md, timeout=10))

    def test_tokens_and_roles(self):
        self.assertEqual(self.raw(())[0], grpc.StatusCode.UNAUTHENTICATED)
        self.assertEqual(self.raw((("authorization", "Bearer " + "0" * 64),))[0], grpc.StatusCode.UNAUTHENTICATED)
        self.assertEqual(self.raw((("authorization", self.stack.token("viewer")),))[0], grpc.StatusCode.UNAUTHENTICATED)
        self.assertEqual(self.raw((("authorization", "Bearer " + self.stack.token("viewer")),))[0], grpc.StatusCode.OK)
        viewer = self.stack.lab("viewer")
        code, why = code_of(lambda: viewer.start_run("payload-step", duration_s=1))
        self.assertEqual(code, grpc.StatusCode.PERMISSION_DENIED)
        self.assertIn("viewer", why)
        self.assertEqual(code_of(lambda: viewer.acquire_lease())[0], grpc.StatusCode.PERMISSION_DENIED)
        op = self.stack.lab("op1")
        self.assertEqual(code_of(lambda: op.break_lease())[0], grpc.StatusCode.PERMISSION_DENIED)
        with op.lease():
            code, why = code_of(lambda: op.apply(self.stack.config))
            self.assertEqual(code, grpc.StatusCode.PERMISSION_DENIED)  # configuration is admin's

    def test_lease_contention_expiry_and_break(self):
        self.release_all()
        op1, op2 = self.stack.lab("op1"), self.stack.lab("op2")
        code, why = code_of(lambda: op1.start_run("payload-step", duration_s=1))
        self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION)
        self.assertIn("acquire", why)
        lease = op1.acquire_lease(ttl_s=1.5)
        self.assertTrue(lease.held)
        self.assertEqual(lease.holder, "op1")
        code, why = code_of(lambda: op2.acquire_lease())
        self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION)
        self.assertIn("'op1'", why)
        code, why = code_of(lambda: op2.start_run("payload-step", duration_s=1))
        self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION)
        self.assertIn("'op1'", why)
        self.assertEqual(code_of(lambda: op2.release_lease(lease.lease_id))[0], grpc.StatusCode.FAILED_PRECONDITION)
        seen = op2.status().lease  # still op1's, and its handle is only op1's to see
        self.assertTrue(seen.held)
        self.assertEqual(seen.holder, "op1")
        self.assertEqual(seen.lease_id, "")
        self.assertNotEqual(op1.status().lease.lease_id, "")
        # Its expiry frees it (1.5 s): the status says so, within a deadline.
        wait_for("the 1.5 s lease to expire", lambda: not op2.status().lease.held, 30, seen=lambda: op2.status().lease)
        l2 = op2.acquire_lease(ttl_s=60)
        self.assertEqual(l2.holder, "op2")
        self.assertEqual(code_of(lambda: op1.renew_lease(lease.lease_id))[0], grpc.StatusCode.FAILED_PRECONDITION)
        broken = self.admin.break_lease("maintenance")
        self.assertEqual(broken.holder, "op2")
        self.assertTrue(op1.acquire_lease().held)
        # Abort, the emergency stop, needs no lease.
        r = op2.abort()
        self.assertTrue(r.accepted)
        code_of(op1.clear_fault)
        self.release_all()

    def test_tls_wrong_ca_and_plaintext_are_refused(self):
        other = Stack()
        try:
            wrong = Lab(self.stack.server, token=self.stack.token("admin"), ca=other.path("pki", "ca.pem"), timeout=5)
            self.assertEqual(code_of(wrong.status)[0], grpc.StatusCode.UNAVAILABLE)
        finally:
            other.close()
        plain = Lab(self.stack.server, token=self.stack.token("admin"), insecure=True, timeout=5)
        self.assertEqual(code_of(plain.status)[0], grpc.StatusCode.UNAVAILABLE)

    def test_plaintext_only_on_loopback(self):
        r = subprocess.run([os.path.join(BIN, "mrac-gateway"), "--insecure", "--listen", "0.0.0.0:0", "--tokens",
                            self.stack.path("tokens", "tokens")], capture_output=True, text=True, timeout=30,
                           env=self.stack.env)
        self.assertEqual(r.returncode, 2)
        self.assertIn("loopback", r.stderr)
        os.chmod(self.stack.path("tokens", "tokens"), 0o644)
        try:
            r = subprocess.run([os.path.join(BIN, "mrac-gateway"), "--insecure", "--tokens",
                                self.stack.path("tokens", "tokens")], capture_output=True, text=True, timeout=30)
            self.assertEqual(r.returncode, 2)
            self.assertIn("chmod 600", r.stderr)
        finally:
            os.chmod(self.stack.path("tokens", "tokens"), 0o600)

    def test_mutual_tls(self):
        st = Stack()
        try:
            st.up(gateway_args=["--client-ca", st.path("pki", "ca.pem")], healthy=False)
            with_cert = st.lab("viewer", client_cert=st.path("pki", "client.pem"), client_key=st.path("pki", "client.key"))
            wait_for("the gateway that asks for client certificates to serve", lambda: with_cert.health() == "SERVING", 20)
            self.assertEqual(code_of(with_cert.status)[0], grpc.StatusCode.OK)
            without = st.lab("viewer", timeout=5)
            self.assertEqual(code_of(without.status)[0], grpc.StatusCode.UNAVAILABLE)
        finally:
            st.close()

    def test_every_mutation_is_audited_and_no_token_is_logged(self):
        self.release_all()
        op = self.stack.lab("op1")
        code_of(lambda: op.start_run("payload-step", duration_s=1, request_id="audit-refused-1"))
        with op.lease():
            run = op.start_run("payload-step", duration_s=1.5, request_id="audit-start-1")
            freeze = code_of(lambda: op.freeze(request_id="audit-freeze-1"))
            resume = code_of(lambda: op.resume(request_id="audit-resume-1"))
            op.wait(run, stall_s=60)
            refused = code_of(lambda: op.freeze(request_id="audit-freeze-2"))  # no run: the estimator refuses
        code_of(lambda: self.stack.lab("viewer").abort(request_id="audit-viewer-1"))
        code_of(lambda: Lab(self.stack.server, token="f" * 64, ca=self.stack.path("pki", "ca.pem")).abort(
            request_id="audit-unauth-1"))
        out = subprocess.run([os.path.join(BIN, "mrac"), "ctl", "--timeout", "2", "audit"], env=self.stack.env,
                             capture_output=True, text=True, timeout=60).stdout
        entries = {e["request_id"]: e for e in map(json.loads, out.splitlines())}
        self.assertEqual(entries["audit-refused-1"]["code"], "FAILED_PRECONDITION")
        self.assertEqual(entries["audit-refused-1"]["who"], "op1")
        self.assertEqual(entries["audit-start-1"]["code"], "OK")
        self.assertEqual(entries["audit-start-1"]["run_id"], run.run_id)
        self.assertEqual(entries["audit-freeze-1"]["code"], freeze[0].name)
        self.assertEqual(entries["audit-freeze-1"]["method"], "FreezeAdaptation")
        self.assertEqual(entries["audit-resume-1"]["code"], resume[0].name)
        self.assertEqual(entries["audit-freeze-2"]["code"], "FAILED_PRECONDITION")
        self.assertEqual(refused[0], grpc.StatusCode.FAILED_PRECONDITION)
        self.assertEqual(entries["audit-viewer-1"]["code"], "PERMISSION_DENIED")
        self.assertEqual(entries["audit-unauth-1"]["code"], "UNAUTHENTICATED")
        self.assertTrue(any(e["method"] == "AcquireLease" and e["who"] == "op1" for e in entries.values()) or
                        "AcquireLease" in out)
        log = self.stack.log("gateway")
        self.assertIn("request_id=audit-freeze-1", log)
        for name in ("admin", "op1", "op2", "viewer"):
            self.assertNotIn(self.stack.token(name), log)
            self.assertNotIn(self.stack.token(name), out)


class BadInput(StackCase):

    CONFIGS = [
        ({"design": {"fc": 30000}}, "design.fc"),
        ({"design": {"fs": 10}}, "fs"),
        ({"estimator": {"kappa": 0}}, "estimator.kappa"),
        ({"estimator": {"gamma": [1, 2]}}, "estimator.gamma"),
        ({"estimator": {"law": "magic"}}, "estimator.law"),
        ({"estimator": {"map_every": 0}}, "map_every"),
        ({"estimator": {"theta_delay": 10}}, "theta_delay"),
        ({"loop": {"safe_u": 50}}, "loop.safe_u"),
        ({"loop": {"clock": "sometimes"}}, "loop.clock"),
        ({"loop": {"clock": "realtime", "daq": "dds"}}, "loop.clock = realtime with loop.daq = dds"),
        ({"loop": {"guard": {"max_error_um": -1}}}, "max_error_um"),
        ({"loop": {"harmonics": 99}}, "loop.harmonics"),
        ({"loop": {"rt": {"priority": 10}}}, "loop.rt"),
        ({"twin": {"mode": "real"}}, "twin.mode"),
        ({"dds": {"domain": 3}}, "dds"),
        ({"nonsense": 1}, "nonsense"),
        ({"design": {"fc": "NaN"}}, "design.fc"),
    ]
    SPECS = [
        ({"duration_s": -1}, "spec.duration_s"),
        ({"amplitude_um": 500}, "spec.amplitude_um"),
        ({"fr_hz": 0}, "spec.fr_hz"),
        ({"initial_estimate_scale": 100}, "spec.initial_estimate_scale"),
        ({"change_time_s": -2}, "spec.change_time_s"),
        ({"amplitude_um": float("nan")}, "spec.amplitude_um"),
        ({"fr_hz": float("inf")}, "spec.fr_hz"),
        ({"clock": 7}, "spec.clock"),
        ({"reference": 9}, "spec.reference"),
        ({"initial_estimate": (-1.0, 127.0, 18.1e6)}, "spec.initial_estimate"),
        ({"change_time_s": 1.0, "no_payload_change": True}, "no_payload_change"),
    ]

    def test_invalid_configurations_name_the_field_and_change_nothing(self):
        before = self.admin.status()
        with self.admin.lease():
            for cfg, field in self.CONFIGS:
                with self.subTest(cfg=cfg):
                    for call in (self.admin.validate, self.admin.apply):
                        code, why = code_of(lambda: call(cfg))
                        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, why)
                        self.assertIn(field, why)
            msg = pb.Configuration()
            msg.estimator.law = 42
            code, why = code_of(lambda: self.admin.apply(msg))
            self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
            self.assertIn("estimator.law = 42", why)
            msg = pb.Configuration()
            msg.loop.safe_u = float("-inf")
            code, why = code_of(lambda: self.admin.apply(msg))
            self.assertIn("loop.safe_u", why)
            code, why = code_of(lambda: self.admin.validate("x" * 300000))
            self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
            self.assertIn("bytes", why)
            code, why = code_of(lambda: self.admin.validate("y" * (5 << 20)))
            self.assertEqual(code, grpc.StatusCode.RESOURCE_EXHAUSTED)
            code, why = code_of(lambda: self.admin.start_run("payload-step", duration_s=1, request_id="a b"))
            self.assertIn("request_id", why)
        after = self.admin.status()
        self.assertEqual(after.config_id, before.config_id)
        self.assertEqual(after.state, pb.NODE_STATE_INACTIVE)
        self.assertEqual(after.run_id, before.run_id)

    def test_a_realtime_run_over_the_dds_daq_is_refused_with_the_reason(self):
        # `mrac lab run start --clock realtime` on a lab whose loop takes its samples from
        # mrac-plant over DDS (daq: dds, the lab's default): a realtime loop cannot wait for a
        # round trip every 25 us, and the start is refused saying so (once it ran 3 s in 36 s
        # and ended "completed" with 1.3 million overruns).
        st = self.stack
        first = self.admin.status().config_id
        with self.admin.lease():
            self.admin.apply({"loop": {"clock": "lockstep", "daq": "dds", "estimator_timeout_ms": 10000}})
            try:
                before = self.admin.status()
                r = st.mrac("run", "start", "--preset", "payload-step", "--duration", "1", "--clock", "realtime", who="admin")
                self.assertEqual(r.returncode, 2, r.stdout + r.stderr)
                self.assertIn("the run's clock = realtime with loop.daq = dds", r.stderr)
                self.assertIn("a realtime period of 25 us", r.stderr)
                after = self.admin.status()
                self.assertEqual(after.run_id, before.run_id, "a run started")
            finally:
                self.admin.apply(st.config)
        # The stack's own configuration back in force (the loop's status says so) before the
        # next test compares configurations.
        wait_for("the stack's configuration in force again", lambda: self.admin.status().config_id >= first + 2, 30,
                 seen=lambda: self.admin.status().config_id)

    def test_the_same_bad_yaml_is_refused_as_by_every_program(self):
        # tests/support/bad_yaml.json, the table tests/cli/test_validation.cpp runs through mrac
        # design, mrac sim and each service: the gateway refuses each case with INVALID_ARGUMENT
        # and the same words; `mrac lab config validate` exits 2 (a directory: refused by the
        # client, which reads the file).
        with open(os.path.join(os.path.dirname(__file__), "..", "support", "bad_yaml.json")) as f:
            cases = json.load(f)["cases"]
        self.assertGreaterEqual(len(cases), 6)
        for case in cases:
            with self.subTest(case=case["name"]):
                if case["yaml"] is None:
                    r = self.stack.mrac("config", "validate", self.stack.dir, who="viewer")
                    self.assertEqual(r.returncode, 2, r.stderr)
                    self.assertIn(case["words"], r.stderr)
                    continue
                code, why = code_of(lambda: self.admin.validate(case["yaml"]))
                self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, why)
                self.assertIn(case["words"], why)
                path = self.stack.path("bad-%s.yaml" % case["name"])
                with open(path, "w") as f:
                    f.write(case["yaml"])
                r = self.stack.mrac("config", "validate", path, who="viewer")
                self.assertEqual(r.returncode, 2, r.stderr)
                self.assertIn(case["words"], r.stderr)

    def test_invalid_run_specs_name_the_field_and_start_nothing(self):
        before = self.admin.status()
        with self.admin.lease():
            for fields, field in self.SPECS:
                with self.subTest(fields=fields):
                    code, why = code_of(lambda: self.admin.start_run("payload-step", **fields))
                    self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, why)
                    self.assertIn(field, why)
            # Neither a built-in preset nor one kept on the gateway (docs/runs.md): both named.
            code, why = code_of(lambda: self.admin.start_run("fig-99", duration_s=1))
            self.assertEqual(code, grpc.StatusCode.NOT_FOUND, why)
            self.assertIn("presets/fig-99", why)
            self.assertIn("spec.preset", why)
            for bad in ("runs/abc", "run/1", "runs/", "runs/0"):
                self.assertEqual(code_of(lambda: self.admin.get_run(bad))[0], grpc.StatusCode.INVALID_ARGUMENT)
            self.assertEqual(code_of(lambda: self.admin.get_run("runs/12345"))[0], grpc.StatusCode.NOT_FOUND)
            r = pb.StreamSamplesRequest(decimate=50000)
            self.assertEqual(code_of(lambda: list(self.admin.stub.StreamSamples(r, metadata=self.admin._md)))[0],
                             grpc.StatusCode.INVALID_ARGUMENT)
            for ttl in (1e9, -1, 0.5, 3601):  # a bad field is INVALID_ARGUMENT and named
                code, why = code_of(lambda: self.admin.acquire_lease(ttl_s=ttl))
                self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, (ttl, why))
                self.assertIn("ttl_s", why)
        after = self.admin.status()
        self.assertEqual(after.run_id, before.run_id)
        self.assertEqual(after.state, pb.NODE_STATE_INACTIVE)


class Faults(StackCase):

    def test_loop_killed_then_restarted(self):
        st = self.stack
        st.kill("loop")
        t0 = time.monotonic()
        t_ns = st.wait_healthy("NOT_SERVING", timeout=10)
        self.assertLess(t_ns - t0, 3.0)
        lab = st.lab("op1")
        self.assertEqual(code_of(lab.config)[0], grpc.StatusCode.UNAVAILABLE)
        with lab.lease():
            code, why = code_of(lambda: lab.start_run("payload-step", duration_s=1))
            self.assertEqual(code, grpc.StatusCode.UNAVAILABLE)
            self.assertIn("mrac-loop", why)
        self.assertFalse(lab.status().loop_reachable)
        # The gateway is a managed node as the services are: its own status says it is
        # inactive, and why, while it cannot serve, and active again once it serves.
        def gateway_node(state, deadline_s):
            # The status stream (WatchStatus), with deadline_s as its gRPC deadline.
            seen = []
            try:
                for s in lab.stub.WatchStatus(pb.WatchStatusRequest(period_ms=100), metadata=lab._md, timeout=deadline_s):
                    seen = [n for n in s.nodes if n.node == "mrac-gateway"]
                    if seen and seen[0].state == state:
                        return seen[0]
            except grpc.RpcError as e:
                if e.code() != grpc.StatusCode.DEADLINE_EXCEEDED:
                    raise
            self.fail("no mrac-gateway node in state %d within %.0f s; saw %s" % (state, deadline_s, seen))
        down = gateway_node(pb.NODE_STATE_INACTIVE, 10)
        self.assertIn("mrac-loop", down.reason)
        st.start_loop(wait=True)  # until the gateway serves again
        self.assertEqual(code_of(lab.config)[0], grpc.StatusCode.OK)
        self.assertEqual(gateway_node(pb.NODE_STATE_ACTIVE, 10).reason, "serving")

    def test_gateway_killed_mid_run_the_run_goes_on(self):
        st = self.stack
        lab = st.lab("op1")
        lease = lab.acquire_lease(ttl_s=60)
        run = lab.start_run("payload-step", duration_s=2, change_time_s=1)
        # Mid-run: the loop has taken samples of this run (its status, through the gateway).
        wait_for("run %d under way (the loop has taken samples of it)" % run.run_id,
                 lambda: (lambda s: s.run_id == run.run_id and s.run_active and s.counters.k > 0)(lab.status()), 60,
                 seen=lambda: "run %d, active %s, k %d" % (lab.status().run_id, lab.status().run_active,
                                                           lab.status().counters.k))
        port = st.port
        st.kill("gateway")  # SIGKILL, and reaped
        st.start_gateway(port=port, wait=True)
        lab2 = st.lab("viewer")
        cur = lab2.get_run("runs/current")
        self.assertEqual(cur.run_id, run.run_id)
        done = lab2.wait(run, stall_s=60)
        self.assertEqual(done.summary.end, pb.RUN_END_COMPLETED)
        self.assertEqual(done.summary.samples, 80000)
        self.assertEqual(done.summary.estimator_losses, 0)
        del lease  # the new gateway has no lease: held by nobody
        self.assertFalse(lab2.status().lease.held)

    def test_deadline_is_honoured(self):
        st = self.stack
        lab = st.lab("op1")
        # The gateway must know the estimator first (its status is best effort, every 200 ms).
        wait_for("the gateway to have the estimator's status, less than 1 s old",
                 lambda: any(n.node == "mrac-estimator" and n.age_s < 1.0 for n in lab.status().nodes), 20,
                 seen=lambda: [(n.node, round(n.age_s, 2)) for n in lab.status().nodes])
        with lab.lease():
            st.kill("estimator", signal.SIGTSTP)  # the supervisor stops the service (SIGSTOP), then itself
            try:
                fast = st.lab("op1", timeout=0.6)
                t0 = time.monotonic()
                code, why = code_of(fast.freeze)
                self.assertEqual(code, grpc.StatusCode.DEADLINE_EXCEEDED, why)
                self.assertLess(time.monotonic() - t0, 2.0)
                # An abort does not wait behind a call that waits for a reply.
                slow = threading.Thread(target=lambda: code_of(st.lab("op1", timeout=2).freeze))
                slow.start()
                time.sleep(0.3)  # the experiment: the slow call in flight when the abort is sent
                t0 = time.monotonic()
                self.assertTrue(st.lab("op2").abort().accepted)
                self.assertLess(time.monotonic() - t0, 1.0)
                slow.join()
            finally:
                st.kill("estimator", signal.SIGCONT)
        # The estimator is back (fresh status) before the next test runs.
        wait_for("the estimator back after SIGCONT (its status less than 0.5 s old)",
                 lambda: any(n.node == "mrac-estimator" and n.age_s < 0.5 for n in lab.status().nodes), 20,
                 seen=lambda: [(n.node, round(n.age_s, 2)) for n in lab.status().nodes])


class Identification(StackCase):
    """Measuring the stage through the gateway (docs/ident.md): an identification run started
    from Python and from mrac lab, its response and fit from GetIdentification, Table I of the
    stack's twin found; the run's samples equal the offline `mrac ident`'s fit; what cannot be
    identified is refused with the reason."""
    recorder = False
    TABLE1 = (2.33e6, 131.0, 21.9e6)  # the twin's stage without the payload

    def tearDown(self):
        self.release_all()  # a failed check leaves no lease for the next test

    def test_python_identifies_the_twin_and_the_fit_is_the_offline_one(self):
        lab = self.stack.lab("op1")
        viewer = self.stack.lab("viewer")
        with lab.lease(ttl_s=60):
            m = lab.identify("multisine", amplitude=2.0, period=4096, periods=6, lines=40)
        b0, a1, a0 = self.TABLE1
        f0 = (a0 ** 0.5) / (2 * 3.141592653589793)
        sys.stderr.write("[test] %r\n" % (m,))
        self.assertLess(abs(m.b0.value / b0 - 1), 0.02)
        self.assertLess(abs(m.a0.value / a0 - 1), 0.02)
        self.assertLess(abs(m.f0_hz.value / f0 - 1), 0.005)
        self.assertGreater(m.b0.sigma, 0)
        self.assertEqual(m.excitation, "multisine")
        self.assertTrue(m.open_loop)
        self.assertEqual(len(m.f_hz), len(m.h))
        self.assertGreater(len(m.f_hz), 30)
        self.assertEqual(m.samples, 7 * 4096)
        # The same samples give the same fit offline: mrac ident of the stack's configuration.
        off = json.loads(subprocess.run(
            [os.path.join(BIN, "mrac"), "ident", "--config", self.stack.config, "--period", "4096", "--periods", "6",
             "--lines", "40", "--json", "--no-progress"], env=self.stack.env, capture_output=True, text=True,
            check=True, timeout=300).stdout)
        self.assertEqual(off["fit"]["b0"]["value"], m.b0.value)
        self.assertEqual(off["fit"]["f0_hz"]["value"], m.f0_hz.value)
        again = viewer.get_identification(m.run)  # a viewer may read it
        self.assertEqual(again.b0, m.b0)
        # Samples and estimates with their time axis in seconds and their units.
        s = viewer.samples(m.run)
        self.assertEqual(s["fs_hz"], 40000.0)
        self.assertEqual(len(s["t_s"]), m.samples)
        self.assertEqual(s["t_s"][-1], (m.samples - 1) / 40000.0)
        self.assertEqual((s["units"]["t_s"], s["units"]["y"], s["units"]["u"]), ("s", "um", "V"))
        est = viewer.estimates(m.run)
        self.assertGreater(len(est["t_s"]), 0)
        self.assertEqual(est["units"]["b0"], "um/(s^2 V)")
        try:
            import pandas  # noqa: F401
        except ImportError:
            pandas = None
        if pandas is not None:
            f = viewer.samples(m.run, as_frame=True)
            self.assertEqual(list(f.columns), ["k", "r_um", "y_m_um", "y_um", "u_V"])
            self.assertEqual(f.index.name, "t_s")
            self.assertEqual(list(m.frame().columns), ["f_hz", "magnitude_db", "phase_deg", "coherence", "h"])
        # Not an identification run, or one still running: refused with the reason.
        with lab.lease(ttl_s=60):
            run = lab.start_run("stationary-1", duration_s=0.2)
            lab.wait(run, timeout=600)
        code, details = code_of(lambda: viewer.get_identification(run))
        self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION)
        self.assertIn("is not an identification run (its reference is triangle", details)
        code, details = code_of(lambda: viewer.identify())
        self.assertEqual(code, grpc.StatusCode.PERMISSION_DENIED, details)
        code, details = code_of(lambda: viewer.get_identification("runs/x"))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)

    def test_the_gain_sweep_through_the_gateway_is_the_offline_one(self):
        lab = self.stack.lab("op1")
        with lab.lease(ttl_s=60):
            pts = lab.gain_sweep([0.3, 3, 30], cycles=4, settle_s=0.3)
        sys.stderr.write("[test] Fig. 4 through the gateway: %s\n" % ", ".join(
            "%g V %+.2f %%" % (p.amplitude_v, 100 * p.relative_change) for p in pts))
        self.assertEqual(pts[0].relative_change, 0.0)
        self.assertGreater(pts[2].relative_change, pts[1].relative_change)
        self.assertGreater(pts[2].relative_change, 0.2)  # the twin's play operators at 30 V: +27.5 %
        # The same runs offline (mrac ident --sweep of the stack's configuration): equal gains.
        off = json.loads(subprocess.run(
            [os.path.join(BIN, "mrac"), "ident", "--config", self.stack.config, "--sweep", "0.3,3,30", "--sweep-cycles", "4",
             "--sweep-settle", "0.3", "--json"], env=self.stack.env, capture_output=True, text=True, check=True,
            timeout=300).stdout)
        self.assertEqual([p["gain_um_per_v"] for p in off["points"]], [p.gain_um_per_v for p in pts])

    def test_mrac_lab_ident_writes_a_plant_that_mrac_design_takes(self):
        out = os.path.join(self.stack.dir, "ident-out")
        r = self.stack.mrac("lease", "acquire", "--ttl", "300", who="op2")
        self.assertEqual(r.returncode, 0, r.stderr)
        lease = r.stdout.strip().split()[0]
        self.assertIn("the lease is held by op2 until ", r.stderr)
        self.assertIn("(in 300 s)", r.stderr)
        r = self.stack.mrac("ident", "--excitation", "prbs", "--periods", "4", "--out", out, who="op2")
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        self.assertIn("the fit of eq. (1)", r.stdout)
        for f in ("response.csv", "ident.json", "plant.yaml"):
            self.assertTrue(os.path.exists(os.path.join(out, f)), f)
        r = self.stack.mrac("run", "show", who="viewer")
        self.assertIn(": completed, identification: prbs of 2 V at the DAC (open loop) in [20, 2000] Hz", r.stdout)
        d = subprocess.run([os.path.join(BIN, "mrac"), "design", "--json", "--from", os.path.join(out, "plant.yaml")],
                           env=self.stack.env, capture_output=True, text=True, timeout=120)
        self.assertEqual(d.returncode, 0, d.stderr)
        self.assertLess(abs(json.loads(d.stdout)["plant"]["b0"] / self.TABLE1[0] - 1), 0.02)
        r = self.stack.mrac("ident", "--sweep", "0.3,3", "--sweep-cycles", "4", "--sweep-settle", "0.3", who="op2")
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        self.assertIn("the gain at 10 Hz against the amplitude", r.stdout)
        r = self.stack.mrac("ident", "--excitation", "pink", who="op2")
        self.assertEqual(r.returncode, 2)
        self.assertIn("excitation 'pink'", r.stderr)
        self.stack.mrac("lease", "release", lease, who="op2")


class RunBook(StackCase):
    """Experiments and their context (docs/runs.md): presets kept on the gateway (roles,
    checks, versions), runs started from them recording the preset and its version, run notes
    set at the start and edited, the run list searched by every filter, the notes in the run's
    recording, and all of it still there after the gateway is killed and started again —
    through Python and through mrac lab."""

    def tearDown(self):
        self.release_all()

    def test_presets_runs_from_them_their_notes_and_the_search(self):
        st = self.stack
        op, op2, viewer = st.lab("op1"), st.lab("op2"), st.lab("viewer")
        code, why = code_of(lambda: viewer.create_preset("tri-short", fr_hz=50.0))
        self.assertEqual(code, grpc.StatusCode.PERMISSION_DENIED, why)
        code, why = code_of(lambda: op.create_preset("Tri", fr_hz=50.0))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, why)
        self.assertIn("preset_id = 'Tri'", why)
        code, why = code_of(lambda: op.create_preset("fast", fr_hz=5000.0))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, why)
        self.assertIn("fr_hz", why)
        self.assertIn("5000", why)
        p = op.create_preset("tri-short", "a short Fig. 10", duration_s=1.0, change_time_s=0.5, sample="P-611 #3",
                             tags=["fig10"])
        self.assertEqual((p.name, p.version, p.updated_by), ("presets/tri-short", 1, "op1"))
        code, why = code_of(lambda: op2.create_preset("tri-short", fr_hz=10.0))
        self.assertEqual(code, grpc.StatusCode.ALREADY_EXISTS, why)
        p2 = op2.update_preset("tri-short", amplitude_um=3.0)
        self.assertEqual((p2.version, p2.updated_by), (2, "op2"))
        self.assertEqual((p2.spec.amplitude_um, p2.spec.duration_s), (3.0, 1.0))  # over the latest
        code, why = code_of(lambda: op.update_preset("tri-short", fr_hz=10.0, expected_version=1))
        self.assertEqual(code, grpc.StatusCode.ABORTED, why)
        self.assertIn("its latest version is 2 (updated by op2)", why)
        self.assertFalse(viewer.get_preset("tri-short", version=1).spec.HasField("amplitude_um"))
        self.assertEqual([x.name for x in viewer.list_presets()], ["presets/tri-short"])

        with op.lease(ttl_s=60):
            run = op.start_run("tri-short", notes="first light", tags=["demo"])
            done = op.wait(run, stall_s=60)
            run2 = op.start_run("payload-step", duration_s=0.5, no_payload_change=True, sample="HOPG #2",
                                operator="Alice", tags="drift")
            done2 = op.wait(run2, stall_s=60)
        self.assertEqual(done.summary.end, pb.RUN_END_COMPLETED)
        self.assertEqual((done.preset, done.preset_version), ("presets/tri-short", 2))
        self.assertEqual((done.spec.amplitude_um, done.spec.duration_s), (3.0, 1.0))
        self.assertEqual(done.notes.sample, "P-611 #3")  # the preset's
        self.assertEqual(list(done.notes.tags), ["demo", "fig10"])  # its own and the preset's
        self.assertEqual((done.notes.operator, done.notes.notes, done.notes_revision), ("op1", "first light", 1))
        self.assertEqual(done.started_unix_ms, run.run_id // 1000)
        self.assertGreaterEqual(done.ended_unix_ms, done.started_unix_ms)
        self.assertEqual((done2.preset, done2.notes.operator, list(done2.notes.tags)), ("", "Alice", ["drift"]))
        self.assertEqual(viewer.get_preset("tri-short").runs, 1)

        e = op2.set_run_notes(run, notes="first light; creep seen", add_tags=["creep"])
        self.assertEqual((e.notes_revision, e.notes_edited_by), (2, "op2"))
        self.assertGreaterEqual(e.notes_edited_unix_ms, done.ended_unix_ms)  # one host: one clock
        self.assertEqual(list(e.notes.tags), ["creep", "demo", "fig10"])
        self.assertEqual(e.notes.sample, "P-611 #3")  # not given: kept
        code, why = code_of(lambda: viewer.set_run_notes(run, notes="mine"))
        self.assertEqual(code, grpc.StatusCode.PERMISSION_DENIED, why)
        code, why = code_of(lambda: op.set_run_notes(run, add_tags=["no spaces"]))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, why)
        self.assertIn("add_tags[0] = 'no spaces'", why)

        def ids(**kw):
            return [r.run_id for r in viewer.list_runs(**kw)]
        self.assertEqual(ids(preset="tri-short"), [run.run_id])
        self.assertEqual(ids(tags=["demo", "creep"]), [run.run_id])
        self.assertEqual(ids(sample="hopg"), [run2.run_id])
        self.assertEqual(ids(operator="alice"), [run2.run_id])
        self.assertEqual(ids(text="CREEP SEEN"), [run.run_id])
        self.assertEqual(ids(outcome="completed")[:2], [run2.run_id, run.run_id])
        self.assertEqual(ids(outcome=["fault", "active"]), [])
        self.assertEqual(ids(reference="raster"), [])
        self.assertEqual(ids(since=done2.started_unix_ms / 1000.0), [run2.run_id])
        before = ids(until=done2.started_unix_ms / 1000.0)
        self.assertIn(run.run_id, before)
        self.assertNotIn(run2.run_id, before)
        self.assertEqual(ids(page_size=1, outcome="completed", limit=2), [run2.run_id, run.run_id])  # pages, filtered
        code, why = code_of(lambda: viewer.list_runs(tags=["a b"]))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, why)
        self.assertIn("tags[0] = 'a b'", why)

        # The recording of run2 (not edited since) has its notes as metadata.
        def closed():
            return next((r for r in viewer.recordings() if r.run_id == run2.run_id and r.complete), None)
        rec = wait_for("run %d's recording closed" % run2.run_id, closed, 30,
                       seen=lambda: st.log("recorder", tail=2000))
        info = subprocess.run([os.path.join(BIN, "mrac"), "record", "info", os.path.join(st.recordings, rec.file_name),
                               "--json"], capture_output=True, text=True, timeout=60)
        self.assertEqual(info.returncode, 0, info.stderr)
        notes = next(m["entries"] for m in json.loads(info.stdout)["metadata"] if m["name"] == "notes")
        self.assertEqual((notes["run_id"], notes["sample"], notes["operator"], notes["tags"], notes["revision"]),
                         (str(run2.run_id), "HOPG #2", "Alice", "drift", "1"))
        # ... and the gateway's listing of recordings reads them from the file.
        self.assertEqual((rec.sample, rec.operator, list(rec.tags), rec.notes_revision), ("HOPG #2", "Alice", ["drift"], 1))
        r = st.mrac("record", "list", who="viewer")
        self.assertIn(rec.name + ": ", r.stdout)
        self.assertIn("sample 'HOPG #2' [drift]", r.stdout)

        # Killed and started again: the book is the gateway's disk, not its memory.
        st.kill("gateway")
        st.start_gateway(wait=True)
        viewer = st.lab("viewer")
        again = viewer.get_run(run)
        self.assertEqual((again.notes_revision, list(again.notes.tags), again.preset_version), (2, ["creep", "demo", "fig10"], 2))
        self.assertEqual(again.summary.end, pb.RUN_END_COMPLETED)
        self.assertEqual(viewer.get_preset("tri-short").version, 2)
        self.assertEqual(ids(tags="creep"), [run.run_id])
        self.assertEqual(op.delete_preset("tri-short"), 2)
        code, why = code_of(lambda: viewer.get_preset("tri-short"))
        self.assertEqual(code, grpc.StatusCode.NOT_FOUND, why)
        self.assertEqual(viewer.get_run(run).preset, "presets/tri-short")  # the run keeps its record

    def test_mrac_lab_presets_notes_and_the_run_list(self):
        st = self.stack
        r = st.mrac("preset", "create", "cli-tri", "--preset", "payload-step", "--duration", "0.5", "--no-change",
                    "--description", "the CLI's", "--tag", "cli", who="op1")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("presets/cli-tri version 1, updated by op1", r.stdout)
        r = st.mrac("preset", "create", "payload-step", "--duration", "1", who="op1")
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn("a built-in preset's name", r.stderr)
        r = st.mrac("preset", "update", "cli-tri", "--amplitude", "2", who="op1")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("presets/cli-tri version 2", r.stdout)
        r = st.mrac("preset", "update", "cli-tri", "--fr", "2", "--expected-version", "1", who="op2")
        self.assertEqual(r.returncode, 4, r.stderr)
        self.assertIn("ABORTED", r.stderr)
        r = st.mrac("preset", "show", "cli-tri", "--version", "1", "--json", who="viewer")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertNotIn("amplitude_um", json.loads(r.stdout)["spec"])
        r = st.mrac("preset", "list", who="viewer")
        self.assertRegex(r.stdout, r"presets/cli-tri +v2 ")
        lease = st.mrac("lease", "acquire", "--ttl", "60", who="op1")
        self.assertEqual(lease.returncode, 0, lease.stderr)
        try:
            r = st.mrac("--json", "run", "start", "--preset", "cli-tri", "--sample", "mica", "--tag", "x1",
                        "--notes", "from the CLI", "--wait", who="op1")
            self.assertEqual(r.returncode, 0, r.stderr)
        finally:
            st.mrac("lease", "release", lease.stdout.strip(), who="op1")
        run = json.loads(r.stdout)
        self.assertEqual((run["preset"], run["preset_version"]), ("presets/cli-tri", 2))
        self.assertEqual((run["notes"]["sample"], run["notes"]["tags"]), ("mica", ["cli", "x1"]))
        self.assertEqual(run["spec"]["amplitude_um"], 2.0)
        r = st.mrac("run", "notes", run["name"], "--notes", "ok", "--untag", "x1", who="op2")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("notes revision 2 by op2", r.stdout)
        self.assertIn("notes: ok", r.stdout)
        r = st.mrac("run", "list", "--tag", "cli", "--since", "30m", "--outcome", "completed,stopped", who="viewer")
        self.assertEqual(r.returncode, 0, r.stderr)
        lines = r.stdout.strip().split("\n")
        self.assertEqual(len(lines), 1, r.stdout)
        self.assertTrue(lines[0].startswith(run["name"]), lines[0])
        for part in ("completed", "presets/cli-tri v2", "sample 'mica'", "[cli]", "by op1"):
            self.assertIn(part, lines[0])
        r = st.mrac("run", "list", "--sample", "no such sample", who="viewer")
        self.assertIn("no runs known to the gateway match", r.stdout)
        r = st.mrac("run", "list", "--since", "yesterday", who="viewer")
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn("--since 'yesterday' is not a time", r.stderr)
        r = st.mrac("run", "show", run["name"], who="viewer")
        self.assertIn("from presets/cli-tri version 2", r.stdout)
        r = st.mrac("preset", "delete", "cli-tri", who="op1")
        self.assertIn("deleted presets/cli-tri (2 versions)", r.stdout)


class Docs(StackCase):
    """The Python client's documented examples, run as tests: every docstring example of
    nanomrac_lab against this stack, in the order of the source, in one namespace (lab: the
    admin's Lab; pb, os, time, tmp; SERVER, CA, VIEWER_TOKEN to connect), module after module
    (errors, client, the stage's, the recordings', the lease's), as a session of the lab's would
    go — and every public call of Lab has one, none skipped."""

    def test_the_documented_examples_run(self):
        import doctest
        import inspect
        import io
        import nanomrac_lab
        import nanomrac_lab.client as client
        import nanomrac_lab._lease as lease_calls
        import nanomrac_lab._recordings as recording_calls
        import nanomrac_lab._stage as stage_calls
        import nanomrac_lab.errors as errors
        # The package's modules in the session's order, each in the order of its source.
        modules = [errors, client, stage_calls, recording_calls, lease_calls]
        finder = doctest.DocTestFinder(exclude_empty=True)
        tests = []
        for m in modules:
            tests += sorted((t for t in finder.find(m) if t.examples), key=lambda t: t.lineno or 0)
        self.assertGreater(len(tests), 40)
        globs = {"lab": self.stack.lab("admin"), "pb": pb, "os": os, "time": time, "tmp": self.stack.path(),
                 "LabError": LabError, "Lab": Lab, "SERVER": self.stack.server, "CA": self.stack.path("pki", "ca.pem"),
                 "VIEWER_TOKEN": self.stack.path("tokens", "viewer.token")}
        runner = doctest.DocTestRunner(verbose=False, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
        report = io.StringIO()
        for t in tests:
            t.globs = globs  # one session: what an example defines, the next ones use
            runner.run(t, out=report.write, clear_globs=False)
        result = runner.summarize(verbose=False)
        self.assertEqual(result.failed, 0, report.getvalue()[-8000:])
        self.assertGreater(result.attempted, 100)
        undocumented = [n for n in dir(client.Lab)  # its own calls and its mixins'
                        if not n.startswith("_") and callable(getattr(client.Lab, n))
                        and ">>>" not in (getattr(client.Lab, n).__doc__ or "")]
        self.assertEqual(undocumented, [])
        for m in modules:
            self.assertNotIn("doctest: +SKIP", inspect.getsource(m))
        self.assertIs(nanomrac_lab.Lab, client.Lab)


class Scans(StackCase):
    """A raster scan of the two-axis stage through the gateway: started, its lines streamed as
    they complete, its progress and frames got, and in Python lab.scan() its frames as arrays
    with their axes in um; the figures equal `mrac scan` of the same configuration."""
    recorder = False

    def test_a_scan_through_the_gateway_equals_mrac_scan(self):
        lab = self.stack.lab("op1")
        viewer = self.stack.lab("viewer")
        streamed = []
        with lab.lease(ttl_s=30):
            s = lab.scan(line_rate_hz=50, range_um=6, lines=8, pixels=64, frames=1, progress=streamed.append)
        self.assertEqual(s["end"], "completed", s["reason"])
        self.assertEqual([l.line for l in streamed], list(range(8)), "every line streamed once, in order")
        f = s["frames"][0]
        self.assertEqual(f["trace_meas"].shape, (8, 64))
        self.assertEqual(len(s["x_um"]), 64)
        self.assertEqual(len(s["y_um"]), 8)
        import numpy as np
        self.assertTrue(np.all(np.diff(s["x_um"]) > 0) and np.all(np.diff(s["y_um"]) > 0))
        self.assertLess(float(np.mean(np.isnan(f["trace_meas"]))), 0.1)
        csv_path = os.path.join(self.stack.dir, "offline-scan.csv")
        off = json.loads(subprocess.run(
            [os.path.join(BIN, "mrac"), "scan", "--config", self.stack.config, "--lines", "8", "--pixels", "64",
             "--json", "--no-progress", "--csv", csv_path], env=self.stack.env, capture_output=True, text=True,
            check=True, timeout=300).stdout)
        o = off["frames"][0]
        for k in ("rms_err_um", "max_err_um", "mismatch_px", "mismatch_measured_px", "usable_fraction"):
            self.assertEqual(f["figures"][k], o[k], k)
        self.assertEqual(f["figures"]["unsettled"], o["unsettled"])
        # Each axis's samples through the gateway are the offline scan's, value for value (the
        # slow axis y's too: its staircase, its own loop's output), and each axis has estimates.
        rows = np.loadtxt(csv_path, delimiter=",", skiprows=1)
        for axis, n in (("x", 0), ("y", 1)):
            got = viewer.samples(s["run"], axis=axis)
            want = rows[rows[:, 2] == n]
            self.assertEqual(got["gaps"], [], axis)
            self.assertEqual(got["summary"].axes, 2)
            self.assertEqual(len(got["k"]), len(want), axis)
            self.assertTrue(np.array_equal(got["k"], want[:, 0].astype(np.uint64)), axis)
            for col, c in (("r", 3), ("y_m", 4), ("y", 5), ("u", 6)):
                self.assertTrue(np.array_equal(got[col], want[:, c]), "axis %s: %s" % (axis, col))
            est = viewer.estimates(s["run"], axis=axis)
            self.assertGreater(len(est["k"]), 0, axis)
        # Axis y's reference rests on the 8 rows' centres (6 um / 8 apart, from -3 + 0.375 um).
        r_y = viewer.samples(s["run"], axis="y")["r"]
        for row in range(8):
            self.assertTrue(np.any(np.abs(r_y - (-2.625 + 0.75 * row)) < 1e-12), "row %d" % row)
        with self.assertRaises(ValueError):
            viewer.samples(s["run"], axis=3)  # refused by the client, naming the range
        pb = Lab.__init__.__globals__["pb"]
        req = pb.StreamSamplesRequest(run=viewer._run_name(s["run"]), axis=5)
        code, details = code_of(lambda: next(iter(viewer.stub.StreamSamples(req, metadata=viewer._md))))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertIn("axis = 5 is out of range [0, 2] (0 x, 1 y, 2 z)", details)
        # Progress and a frame's lines, as a viewer.
        sc = viewer.get_scan(s["run"], lines=True, frame=0)
        self.assertEqual((sc.lines_done, sc.lines_total, sc.time_left_s, sc.active), (8, 8, 0.0, False))
        self.assertEqual(len(sc.lines), 8)
        self.assertEqual(len(sc.frames_done), 1)
        code, details = code_of(lambda: viewer.get_scan(s["run"], frame=3))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertIn("frame = 3 is out of range [0, 0]", details)
        # A run that is not a scan has no scan; a viewer cannot start one.
        with lab.lease(ttl_s=30):
            run = lab.start_run("stationary-1", duration_s=0.05)
            lab.wait(run, stall_s=60)
        code, details = code_of(lambda: viewer.get_scan(run))
        self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION)
        self.assertIn("is not a scan", details)
        code, details = code_of(lambda: viewer.samples(run, axis="y"))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertIn("axis = 1: runs/%d drives 1 axis (0, x)" % run.run_id, details)
        code, _ = code_of(lambda: viewer.start_scan(lines=4, pixels=32))
        self.assertEqual(code, grpc.StatusCode.PERMISSION_DENIED)
        # A bad raster is refused naming the key, before anything starts.
        with lab.lease(ttl_s=30):
            code, details = code_of(lambda: lab.start_scan(lines=4, pixels=5000))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertIn("pixels = 5000 is out of range [2, 1024]", details)

    def test_a_move_through_the_gateway_equals_mrac_move(self):
        # A step of axis y and a jerk-limited move of x through the services: the settling the
        # loop measures equals `mrac move`'s offline, and y's streamed samples reach the target.
        lab = self.stack.lab("op1")
        import numpy as np
        for axis, extra, flags in (("y", dict(step=True), ["--step"]), ("x", dict(velocity_um_s=2000.0), ["--velocity", "2000"])):
            with lab.lease(ttl_s=30):
                m = lab.move(axis, 1.0, **extra)
            self.assertEqual(m["run"].summary.end, Lab.__init__.__globals__["pb"].RUN_END_COMPLETED, m["run"].summary.reason)
            self.assertEqual(m["run"].summary.axes, 2)
            off = json.loads(subprocess.run(
                [os.path.join(BIN, "mrac"), "move", "--config", self.stack.config, "--axis", axis, "--distance", "1",
                 "--json"] + flags, env=self.stack.env, capture_output=True, text=True, check=True, timeout=120).stdout)
            for k in ("stage", "reference_model", "reference"):
                self.assertEqual(m["settle_ms"][k], off["settle_ms"][k], "%s: %s" % (axis, k))
            self.assertEqual(len(m["samples"]["k"]), off["move"]["samples"])
            self.assertLess(abs(m["samples"]["y"][-1] - 1.0), 0.01, axis)
            self.assertTrue(np.isfinite(m["settle_ms"]["stage"]) and m["settle_ms"]["stage"] > 0)
        r = self.stack.mrac("move", "--axis", "y", "--distance", "0.5", "--step", who="op2")
        self.assertNotEqual(r.returncode, 0)  # no lease
        lease = self.stack.mrac("lease", "acquire", "--ttl", "60", who="op2")
        try:
            r = self.stack.mrac("move", "--axis", "y", "--distance", "0.5", "--step", who="op2")
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertIn("move: settles to +-1 % in ", r.stdout)
            r = self.stack.mrac("move", "--axis", "y", "--distance", "500", who="op2")
            self.assertEqual(r.returncode, 2, r.stdout + r.stderr)
            self.assertIn("spec.distance_um = 500 um is out of range [-100, 100]", r.stdout + r.stderr)
        finally:
            self.stack.mrac("lease", "release", lease.stdout.strip(), who="op2")

    def test_uploaded_tables_through_the_gateway_equal_mrac_wave(self):
        # Tables uploaded through the gateway and played on both axes equal `mrac wave` of the
        # same points offline, sample for sample; bad uploads are refused with the reason.
        import numpy as np
        lab = self.stack.lab("op1")
        viewer = self.stack.lab("viewer")
        tx = [0.6 * np.sin(2 * np.pi * i / 100) for i in range(100)]
        ty = [-0.5 + 0.125 * i for i in range(9)]
        with lab.lease(ttl_s=60):
            wx = lab.upload_waveform(tx)
            self.assertEqual((wx.points, wx.name), (100, "waveforms/%d" % wx.id))
            self.assertEqual(lab.upload_waveform(tx).id, wx.id, "the same points, the same id")
            t = lab.play_tables(x=wx, y=ty, divider=20, repeats=3, interpolate=True)
            pb = Lab.__init__.__globals__["pb"]
            self.assertEqual(t["run"].summary.end, pb.RUN_END_COMPLETED, t["run"].summary.reason)
            code, details = code_of(lambda: lab.upload_waveform([0.0] * 262145))
            self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
            self.assertIn("points_um: 262145 points, out of range [1, 262144]", details)
            code, details = code_of(lambda: lab.upload_waveform([0.0, float("nan")]))
            self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
            self.assertIn("points_um[1] = nan is not a finite number", details)
            code, details = code_of(lambda: lab.play_tables(x=987654321))
            self.assertIn("table_x = 987654321: no waveform of that id has been uploaded", details)
        code, _ = code_of(lambda: viewer.upload_waveform([0.0, 1.0]))
        self.assertEqual(code, grpc.StatusCode.PERMISSION_DENIED)
        files = []
        for name, pts in (("x", tx), ("y", ty)):
            path = os.path.join(self.stack.dir, "table-%s.txt" % name)
            with open(path, "w") as f:
                f.write("".join("%r\n" % v for v in pts))
            files.append(path)
        csv_path = os.path.join(self.stack.dir, "offline-wave.csv")
        subprocess.run([os.path.join(BIN, "mrac"), "wave", "--config", self.stack.config, "--x-table", files[0],
                        "--y-table", files[1], "--divider", "20", "--repeats", "3", "--interpolate", "--hold", "30",
                        "--csv", csv_path], env=self.stack.env, capture_output=True, text=True, check=True, timeout=120)
        rows = np.loadtxt(csv_path, delimiter=",", skiprows=1)
        for axis, n in (("x", 0), ("y", 1)):
            want = rows[rows[:, 2] == n]
            got = t[axis]
            self.assertEqual(got["gaps"], [], axis)
            self.assertEqual(len(got["k"]), len(want), axis)
            for col, c in (("r", 3), ("y_m", 4), ("y", 5), ("u", 6)):
                self.assertTrue(np.array_equal(got[col], want[:, c]), "axis %s: %s" % (axis, col))
        # The same files through `mrac lab wave`: uploaded (the same ids), played, completed.
        st = self.stack
        lease = st.mrac("lease", "acquire", "--ttl", "60", who="op2")
        self.assertEqual(lease.returncode, 0, lease.stderr)
        try:
            r = st.mrac("wave", "--x-table", files[0], "--y-table", files[1], "--divider", "20", "--repeats", "3",
                        "--interpolate", who="op2")
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertIn("uploaded waveforms/%d for axis x: 100 points" % wx.id, r.stderr)
            self.assertIn("completed", r.stdout)
            r = st.mrac("wave", "--x-table", csv_path, who="op2")
            self.assertEqual(r.returncode, 2, r.stdout + r.stderr)
            self.assertIn("line 1 'k,t_s,axis,r_um,y_m_um,y_um,u_v' is not a point in um", r.stderr)
        finally:
            st.mrac("lease", "release", lease.stdout.strip(), who="op2")

    def test_a_third_axis_through_the_gateway_equals_mrac_move_and_wave(self):
        # A stage of three axes applied through the gateway (stage.axes 3, z coupled to x): a
        # step of z equals `mrac move --axis z` of the same configuration offline; a table on z
        # (Python and `mrac lab wave --z-table`) equals `mrac wave --z-table`, every axis's
        # samples; the summary and the streams name three axes. Restored to two axes after.
        import numpy as np
        st = self.stack
        lab = self.admin  # a configuration is the admin's
        viewer = st.lab("viewer")
        three = st.path("three.yaml")
        with open(st.config) as f, open(three, "w") as g:
            g.write(f.read() + "stage: {axes: 3, coupling: {x_to_z: 0.02, z_to_y: 0.01}}\n")
        pb = Lab.__init__.__globals__["pb"]
        tz = [0.1 * i for i in range(7)]
        try:
            with lab.lease(ttl_s=60):
                lab.apply(three)
                m = lab.move("z", 1.0, step=True)
                self.assertEqual(m["run"].summary.end, pb.RUN_END_COMPLETED, m["run"].summary.reason)
                self.assertEqual(m["run"].summary.axes, 3)
                t = lab.play_tables(x=[0.5, -0.5], z=tz, divider=40, repeats=2)
                self.assertEqual(t["run"].summary.end, pb.RUN_END_COMPLETED, t["run"].summary.reason)
            off = json.loads(subprocess.run(
                [os.path.join(BIN, "mrac"), "move", "--config", three, "--axis", "z", "--step", "--json"],
                env=st.env, capture_output=True, text=True, check=True, timeout=120).stdout)
            for k in ("stage", "reference_model", "reference"):
                self.assertEqual(m["settle_ms"][k], off["settle_ms"][k], "z: %s" % k)
            self.assertEqual(len(m["samples"]["k"]), off["move"]["samples"])
            self.assertLess(abs(m["samples"]["y"][-1] - 1.0), 0.01)
            files = []
            for name, pts in (("x", [0.5, -0.5]), ("z", tz)):
                path = st.path("table3-%s.txt" % name)
                with open(path, "w") as f:
                    f.write("".join("%r\n" % v for v in pts))
                files.append(path)
            csv_path = st.path("offline-wave3.csv")
            subprocess.run([os.path.join(BIN, "mrac"), "wave", "--config", three, "--x-table", files[0], "--z-table",
                            files[1], "--divider", "40", "--repeats", "2", "--hold", "30", "--csv", csv_path],
                           env=st.env, capture_output=True, text=True, check=True, timeout=120)
            rows = np.loadtxt(csv_path, delimiter=",", skiprows=1)
            got_y = viewer.samples(t["run"], axis="y")
            for axis, n, got in (("x", 0, t["x"]), ("y", 1, got_y), ("z", 2, t["z"])):
                want = rows[rows[:, 2] == n]
                self.assertEqual(got["gaps"], [], axis)
                self.assertEqual(got["summary"].axes, 3, axis)
                self.assertEqual(len(got["k"]), len(want), axis)
                for col, c in (("r", 3), ("y_m", 4), ("y", 5), ("u", 6)):
                    self.assertTrue(np.array_equal(got[col], want[:, c]), "axis %s: %s" % (axis, col))
            self.assertGreater(float(np.max(np.abs(got_y["y"]))), 0.004, "z's coupled motion on y")
            self.assertGreater(len(viewer.estimates(t["run"], axis="z")["k"]), 0)
            lease = st.mrac("lease", "acquire", "--ttl", "60", who="op2")
            self.assertEqual(lease.returncode, 0, lease.stderr)
            try:
                r = st.mrac("wave", "--z-table", files[1], "--divider", "40", who="op2")
                self.assertEqual(r.returncode, 0, r.stderr)
                self.assertIn("for axis z: 7 points", r.stderr)
                self.assertIn("completed", r.stdout)
            finally:
                st.mrac("lease", "release", lease.stdout.strip(), who="op2")
        finally:
            with lab.lease(ttl_s=30):
                lab.apply(st.config)
        # Two axes again: z is refused by name, before anything starts.
        with lab.lease(ttl_s=30):
            code, details = code_of(lambda: lab.move("z", 1.0, step=True))
        self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertIn("move_axis = z: the stage has 2 axes (stage.axes = 2)", details)

    def test_mrac_lab_scan_prints_each_line_and_the_frame(self):
        st = self.stack
        lease = st.mrac("lease", "acquire", "--ttl", "60", who="op2")
        self.assertEqual(lease.returncode, 0, lease.stderr)
        try:
            r = st.mrac("--json", "scan", "--lines", "6", "--pixels", "32", who="op2")
            self.assertEqual(r.returncode, 0, r.stderr)
            sc = json.loads(r.stdout)
            self.assertEqual((sc["lines_done"], sc["lines_total"], sc["end"]), (6, 6, "completed"))
            self.assertEqual(len(sc["frames_done"]), 1)
            self.assertEqual(r.stderr.count("  line "), 6, r.stderr)
            self.assertIn("line 6 of 6 (frame 0, row 5)", r.stderr)
            r = st.mrac("scan", "--lines", "4", "--pixels", "32", "--slow", "zigzag", who="op2")
            self.assertEqual(r.returncode, 2, r.stderr)
            self.assertIn("--slow = 'zigzag' is unknown (allowed: staircase, ramp)", r.stderr)
        finally:
            st.mrac("lease", "release", lease.stdout.strip(), who="op2")


class Streams(StackCase):
    # Measures stream loss next to two busy processes on two cores; a recorder's CPU on top
    # made the fast client's share unpredictable here (its own tests: test_recorder.cpp).
    recorder = False

    def test_a_client_that_stops_reading_does_not_disturb_the_others(self):
        st = self.stack
        lab = st.lab("op1")
        # No BDP probing: the HTTP/2 window stays 64 KiB, so a client that does not read
        # really stops the gateway's writes (otherwise gRPC buffers megabytes for it).
        slow = st.lab("viewer", options=[("grpc.http2.bdp_probe", 0)])
        got = {}
        load = CpuLoad(1)  # one busy process of its own beside whatever else the machine runs
        try:
            slow_stream = slow.stream_samples(max_queue=20)  # opened, then not read until the run ends
            first = []
            t_slow = threading.Thread(target=lambda: first.append(next(slow_stream)))
            fast = threading.Thread(target=lambda: got.__setitem__("s", st.lab("viewer").samples()))
            fast2 = threading.Thread(target=lambda: got.__setitem__("s2", st.lab("viewer").samples(decimate=10)))
            fast.start(), fast2.start(), t_slow.start()
            # No pause: a stream that reaches the gateway after the run began gets it from the
            # start out of the gateway's history (12 s), and the slow one still stops reading.
            with lab.lease():
                run = lab.start_run("payload-step", duration_s=1.5, change_time_s=0.75)
                # Bounded by progress (a loaded machine runs lockstep slowly), then the
                # streams, which end with the run.
                done = lab.wait(run, stall_s=60)
                fast.join(60), fast2.join(60), t_slow.join(60)
        finally:
            load.close()
        self.assertEqual(len(got["s"]["k"]), 60000)
        self.assertEqual(got["s"]["gaps"], [])
        self.assertEqual(len(got["s2"]["k"]), 6000)
        self.assertEqual(done.summary.ring_drops, 0)
        self.assertEqual(done.summary.estimator_losses, 0)
        # The slow client: its gap is reported, then the stream ends with the run.
        rest = list(slow_stream)
        gaps = [b.gap for b in first + rest if b.HasField("gap")]
        self.assertTrue(gaps, "no gap marker for the client that stopped reading")
        self.assertTrue(all(g.cause == "slow-client" for g in gaps), [str(g) for g in gaps])
        received = sum(len(b.r) for b in first + rest)
        lost = sum(g.samples for g in gaps)
        self.assertEqual(received + lost, 60000)
        self.assertTrue((first + rest)[-1].end_of_run)


    def gateway_pid(self):
        """The serving gateway process (the supervised child, not its supervisor)."""
        marker = self.stack.path("tokens")
        found = {}
        for pid in os.listdir("/proc"):
            try:
                with open("/proc/%s/cmdline" % pid, "rb") as f:
                    cmd = f.read().split(b"\0")
                with open("/proc/%s/stat" % pid) as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            if cmd and cmd[0].endswith(b"mrac-gateway") and any(marker.encode() in a for a in cmd):
                found[int(pid)] = ppid
        children = [p for p, pp in found.items() if pp in found]
        self.assertTrue(found, "no mrac-gateway process of this stack")
        return (children or list(found))[0]

    def test_64_streams_hold_no_thread_each(self):
        # gRPC's callback API (services/gateway/stream_pump.hpp): a live stream is a reactor
        # the gateway's one stream pump feeds, not a thread held for the whole stream.
        st = self.stack
        pid = self.gateway_pid()
        threads = lambda: len(os.listdir("/proc/%d/task" % pid))  # noqa: E731
        idle = threads()
        viewer = st.lab("viewer")  # one channel: 64 calls on it, as a dashboard would
        firsts, results, errors = [], {}, []
        lock = threading.Lock()

        def consume(i):
            try:
                n, last = 0, None
                for b in viewer.stream_samples(decimate=400):
                    if n == 0 and len(b.r):
                        with lock:
                            firsts.append(i)
                    n += len(b.r)
                    last = b
                results[i] = (n, last is not None and last.end_of_run)
            except Exception as e:  # noqa: BLE001: said below
                errors.append(repr(e))

        readers = [threading.Thread(target=consume, args=(i,)) for i in range(64)]
        for t in readers:
            t.start()
        lab = st.lab("op1")
        with lab.lease():
            run = lab.start_run("payload-step", duration_s=1, change_time_s=0.5)
            # While the run goes on, every stream has had samples: all 64 are open at once.
            # The most threads seen while they stream is what is judged.
            peak = [idle]

            def all_open():
                peak[0] = max(peak[0], threads())
                return len(firsts) >= 64 or errors
            wait_for("samples on all 64 streams", all_open, 120, seen=lambda: "%d streams, errors %s" % (len(firsts), errors))
            during = max(peak[0], threads())
            lab.wait(run, stall_s=60)
        for t in readers:
            t.join(60)
        self.assertEqual(errors, [])
        self.assertEqual(len(firsts), 64, "streams with samples while the run went on")
        sys.stderr.write("[test] mrac-gateway threads: %d idle, %d with 64 live sample streams\n" % (idle, during))
        self.assertLess(during, 20, "threads with 64 streams (idle: %d)" % idle)
        self.assertLessEqual(during, idle + 3, "the streams added threads")
        # Each stream has the whole run (40 000 samples at 1 in 400) and its end.
        self.assertEqual(sorted(results), list(range(64)))
        for i, (n, ended) in results.items():
            self.assertEqual((n, ended), (100, True), "stream %d" % i)


    def test_the_live_datas_hand_off_runs_ahead_of_the_time_shared_threads(self):
        # The DDS receive threads that hand the samples and estimates to the clients' queues
        # (StageLink's listeners) take SCHED_FIFO 10 (--listener-priority) at their first
        # block: a busy host then delays a client's frames, not the data's arrival at the
        # gateway (docs/web.md, "Performance"). Every other thread stays time-shared.
        st = self.stack
        pid = self.gateway_pid()
        lab = st.lab("op1")
        with lab.lease():
            lab.wait(lab.start_run("payload-step", duration_s=0.5, change_time_s=0.25), stall_s=60)

        def threads():
            got = {}
            for tid in os.listdir("/proc/%d/task" % pid):
                try:
                    with open("/proc/%d/task/%s/stat" % (pid, tid)) as f:
                        fields = f.read().rsplit(")", 1)[1].split()
                except OSError:
                    continue  # a thread that ended
                got[int(tid)] = (int(fields[38]), int(fields[37]))  # (policy, rt_priority): stat's 41st and 40th
            return got
        fifo = {t: p for t, p in threads().items() if p[0] == 1}  # SCHED_FIFO
        with open(os.path.join(st.stack_dir, "logs", "gateway.log"), errors="replace") as f:
            log = f.read()
        said = "a DDS receive thread (the live data's hand-off to the clients) at "
        if os.geteuid() != 0:  # refused: said, with why, and nothing is FIFO
            self.assertIn("(not SCHED_FIFO 10: ", log)
            self.assertEqual(fifo, {})
            return
        self.assertTrue(fifo, "no SCHED_FIFO thread in mrac-gateway after a run: %s" % threads())
        self.assertEqual(set(fifo.values()), {(1, 10)})
        self.assertLessEqual(len(fifo), 2, "only the receive threads: %s" % fifo)
        self.assertIn(said + "SCHED_FIFO 10", log)


MCAP_MAGIC = b"\x89MCAP0\r\n"


def sha256_of(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


class Recordings(StackCase):
    """mrac-recorder's files through the gateway: a run's recording listed, described and
    downloaded byte for byte (also resumed); manual recordings with the roles and the lease
    of the other mutations; names that would leave the directory refused."""

    def wait_for(self, pred, timeout, what):
        return wait_for(what, pred, timeout, seen=lambda: self.stack.log("recorder", tail=3000))

    def test_a_run_is_recorded_listed_and_downloaded(self):
        st = self.stack
        op = st.lab("op1")
        with op.lease():
            run = op.start_run("payload-step", duration_s=1.5, change_time_s=0.75)
            done = op.wait(run, stall_s=60)
        self.assertEqual(done.summary.end, pb.RUN_END_COMPLETED)
        viewer = st.lab("viewer")

        def closed():
            return next((r for r in viewer.recordings() if r.run_id == run.run_id and r.complete), None)
        rec = self.wait_for(closed, 20, "the run's recording was never listed complete")
        self.assertEqual(rec.mode, "run")
        self.assertTrue(rec.name.startswith("recordings/run-%06d-" % run.run_id), rec.name)
        self.assertEqual(rec.name, "recordings/" + rec.file_name)
        self.assertNotIn("/", rec.file_name)
        self.assertFalse(rec.recording)
        self.assertEqual(rec.end, "completed")
        self.assertEqual(rec.rmse_um, done.summary.rmse_um)
        self.assertGreater(rec.message_count, 300)  # 1.5 s of 5 ms sample blocks, at least
        self.assertGreater(rec.end_unix_ns, rec.start_unix_ns)
        self.assertEqual(rec.problem, "")
        on_disk = os.path.join(st.recordings, rec.file_name)
        self.assertEqual(rec.size_bytes, os.path.getsize(on_disk))
        self.assertEqual(viewer.get_recording(rec.name), rec)
        self.assertEqual(viewer.get_recording(rec.file_name).name, rec.name)  # the client adds recordings/

        out = st.path("download.mcap")
        self.assertEqual(viewer.download_recording(rec, out), rec.size_bytes)
        self.assertEqual(sha256_of(out), sha256_of(on_disk))
        with open(out, "rb") as f:
            data = f.read()
        self.assertTrue(data.startswith(MCAP_MAGIC))
        self.assertTrue(data.endswith(MCAP_MAGIC))
        # Resumed from an offset: the rest, exactly.
        half = len(data) // 2 + 7
        chunks = list(viewer.stream_recording(rec.name, offset=half))
        self.assertEqual(chunks[0].offset, half)
        self.assertTrue(chunks[-1].last)
        self.assertTrue(all(c.total_size == len(data) for c in chunks))
        self.assertTrue(all(len(c.data) <= 1 << 20 for c in chunks))
        self.assertEqual(data[:half] + b"".join(c.data for c in chunks), data)
        part = st.path("resumed.mcap")
        with open(part + ".part", "wb") as f:
            f.write(data[:half])
        self.assertEqual(viewer.download_recording(rec, part, resume=True), len(data) - half)
        self.assertEqual(sha256_of(part), sha256_of(on_disk))
        end = list(viewer.stream_recording(rec.name, offset=len(data)))
        self.assertEqual([(c.data, c.last) for c in end], [(b"", True)])
        code, why = code_of(lambda: list(viewer.stream_recording(rec.name, offset=len(data) + 1)))
        self.assertEqual(code, grpc.StatusCode.OUT_OF_RANGE, why)

        # mrac lab record list | download | status
        r = st.mrac("record", "list", "--json", who="viewer")
        self.assertEqual(r.returncode, 0, r.stderr)
        listed = {x["name"]: x for x in json.loads(r.stdout)["recordings"]}
        self.assertIn(rec.name, listed)
        self.assertEqual(int(listed[rec.name]["run_id"]), run.run_id)
        self.assertTrue(listed[rec.name]["complete"])
        r = st.mrac("record", "list", who="viewer")
        self.assertIn(rec.name + ": %d bytes, complete, run" % rec.size_bytes, r.stdout)
        cli = st.path("cli.mcap")
        r = st.mrac("record", "download", rec.name, "-o", cli, who="viewer")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(sha256_of(cli), sha256_of(on_disk))
        self.assertEqual([f for f in os.listdir(st.dir) if ".part" in f], [])
        r = st.mrac("record", "download", "recordings/nope.mcap", "-o", st.path("nope.mcap"), who="viewer")
        self.assertEqual(r.returncode, 4, r.stderr)
        self.assertIn("NOT_FOUND", r.stderr)
        self.assertFalse(os.path.exists(st.path("nope.mcap")))
        r = st.mrac("record", "status", "--json", who="viewer")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(json.loads(r.stdout)["state"], "NODE_STATE_INACTIVE")

    def test_manual_recordings_take_the_roles_and_the_lease(self):
        st = self.stack
        self.release_all()
        viewer, op1, op2 = st.lab("viewer"), st.lab("op1"), st.lab("op2")
        code, why = code_of(lambda: viewer.start_recording("bench"))
        self.assertEqual(code, grpc.StatusCode.PERMISSION_DENIED, why)
        code, why = code_of(lambda: op2.start_recording("bench"))
        self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION, why)
        self.assertIn("acquire", why)
        with op1.lease():
            code, why = code_of(lambda: op2.start_recording("bench"))
            self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION, why)
            self.assertIn("'op1'", why)
            for bad in ("a b", "../x", "x" * 49, "caf\u00e9"):
                code, why = code_of(lambda: op1.start_recording(bad))
                self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, why)
                self.assertIn("label", why)
            rec = op1.start_recording("bench", request_id="rec-start-1")
            self.assertTrue(rec.name.startswith("recordings/bench-") and rec.name.endswith(".mcap"), rec.name)
            self.assertTrue(rec.recording)
            self.assertEqual((rec.mode, rec.label, rec.run_id), ("manual", "bench", 0))
            self.assertEqual(op1.start_recording("bench", request_id="rec-start-1").name, rec.name)  # once
            code, why = code_of(lambda: op1.start_recording("bench"))
            self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION, why)
            self.assertIn("already recording", why)
            self.assertNotIn(st.dir, why)  # file names, never the server's paths
            self.wait_for(lambda: viewer.recorder_status().file == rec.name, 5, "the recorder's status never named it")
            s = viewer.recorder_status()
            self.assertEqual(s.state, pb.NODE_STATE_ACTIVE)
            self.assertGreaterEqual(s.open_files, 1)
            self.assertLess(s.age_s, 3)
            listed = [r for r in viewer.recordings() if r.name == rec.name]
            self.assertEqual(len(listed), 1)
            self.assertTrue(listed[0].recording)
            self.assertFalse(listed[0].complete)
            code, why = code_of(lambda: viewer.stop_recording("bench"))
            self.assertEqual(code, grpc.StatusCode.PERMISSION_DENIED, why)
            code, why = code_of(lambda: op2.stop_recording("bench"))
            self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION, why)
            # Messages in the file (the recorder counts what it wrote; no other file is open).
            self.wait_for(lambda: viewer.recorder_status().written > s.written, 10,
                          "the manual recording got no message")
            stopped = op1.stop_recording("bench")
            self.assertEqual(list(stopped.names), [rec.name])
            self.assertIn(rec.file_name, stopped.reason)
            self.assertNotIn(st.dir, stopped.reason)
            code, why = code_of(lambda: op1.stop_recording("bench"))
            self.assertEqual(code, grpc.StatusCode.FAILED_PRECONDITION, why)
            self.assertIn("no manual recording", why)
            # mrac lab: the same through the CLI (its own lease holder: op1 here)
            r = st.mrac("record", "start", "--label", "cli_1", who="op2")
            self.assertEqual(r.returncode, 4, r.stderr)
        got = self.wait_for(lambda: (lambda r: r if r.complete else None)(viewer.get_recording(rec.name)), 10,
                            "the manual recording was never complete")
        self.assertEqual((got.mode, got.label, got.run_id), ("manual", "bench", 0))
        self.assertFalse(got.recording)
        self.assertGreater(got.message_count, 0)
        self.assertTrue(got.rmse_um != got.rmse_um)  # NaN: no run summary in a manual recording
        self.assertIn(rec.name, [r.name for r in viewer.recordings() if r.mode == "manual"])
        lease = st.mrac("lease", "acquire", who="op2")
        try:
            r = st.mrac("--json", "record", "start", "--label", "cli_1", who="op2")
            self.assertEqual(r.returncode, 0, r.stderr)
            cli = json.loads(r.stdout)
            self.assertTrue(cli["name"].startswith("recordings/cli_1-"), cli)
            r = st.mrac("record", "stop", who="op2")
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertIn("closed", r.stdout)
        finally:
            st.mrac("lease", "release", lease.stdout.strip(), who="op2")
        log = st.log("gateway")
        self.assertIn("method=StartRecording request_id=rec-start-1 result=OK", log)
        self.assertIn("method=StopRecording", log)

    def test_names_never_leave_the_directory(self):
        viewer = self.stack.lab("viewer")
        with open(self.stack.path("secret.mcap"), "wb") as f:  # beside the directory: never reachable
            f.write(MCAP_MAGIC)
        for bad in ("recordings/../secret.mcap", "recordings/../x.mcap", "recordings/a/b.mcap", "recordings/x.txt",
                    "recordings/..mcap", "recordings/.mcap", "recordings/", "runs/1", "/etc/passwd.mcap",
                    "recordings/%2e%2e/secret.mcap", "recordings/x.mcap\x00.txt"):
            with self.subTest(name=bad):
                req = pb.GetRecordingRequest(name=bad)
                code, why = code_of(lambda: viewer.stub.GetRecording(req, metadata=viewer._md, timeout=10))
                self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT, why)
                self.assertIn("name", why)
                dl = pb.DownloadRecordingRequest(name=bad)
                code, _ = code_of(lambda: list(viewer.stub.DownloadRecording(dl, metadata=viewer._md, timeout=10)))
                self.assertEqual(code, grpc.StatusCode.INVALID_ARGUMENT)
        os.symlink(self.stack.path("secret.mcap"), os.path.join(self.stack.recordings, "link.mcap"))
        for name in ("recordings/nope.mcap", "recordings/link.mcap"):
            code, why = code_of(lambda: viewer.get_recording(name))
            self.assertEqual(code, grpc.StatusCode.NOT_FOUND, why)
            self.assertIn(name, why)
            code, why = code_of(lambda: list(viewer.stream_recording(name)))
            self.assertEqual(code, grpc.StatusCode.NOT_FOUND, why)
        self.assertNotIn("recordings/link.mcap", [r.name for r in viewer.recordings()])
        for req in (pb.ListRecordingsRequest(page_size=1001), pb.ListRecordingsRequest(page_token="x"),
                    pb.ListRecordingsRequest(page_token="-1")):
            self.assertEqual(code_of(lambda: viewer._call("ListRecordings", req))[0], grpc.StatusCode.INVALID_ARGUMENT)
        # Pages: offsets as tokens, every file once.
        with open(os.path.join(self.stack.recordings, "extra-1.mcap"), "wb") as f:
            f.write(MCAP_MAGIC)
        with open(os.path.join(self.stack.recordings, "extra-2.mcap"), "wb") as f:
            f.write(b"not mcap")
        first = viewer._call("ListRecordings", pb.ListRecordingsRequest(page_size=1))
        self.assertEqual(len(first.recordings), 1)
        self.assertEqual(first.next_page_token, "1")
        names, token = [], ""
        while True:
            page = viewer._call("ListRecordings", pb.ListRecordingsRequest(page_size=1, page_token=token))
            names += [r.name for r in page.recordings]
            token = page.next_page_token
            if not token:
                break
        self.assertEqual(sorted(names), sorted(r.name for r in viewer.recordings()))
        self.assertEqual(len(names), first.total)
        bad = viewer.get_recording("recordings/extra-2.mcap")
        self.assertFalse(bad.complete)
        self.assertIn("not an MCAP file", bad.problem)
        self.assertNotIn(self.stack.dir, bad.problem)
        for f in ("extra-1.mcap", "extra-2.mcap", "link.mcap"):
            os.remove(os.path.join(self.stack.recordings, f))

    def test_without_a_recorder(self):
        st = self.stack
        op = st.lab("op1")
        st.kill("recorder", signal.SIGTERM)
        try:
            with op.lease():
                t0 = time.monotonic()
                code, why = code_of(lambda: op.start_recording("nobody"))
                self.assertEqual(code, grpc.StatusCode.UNAVAILABLE, why)
                self.assertIn("no mrac-recorder answered", why)
                self.assertLess(time.monotonic() - t0, 8)
            # A recorder that said goodbye stays mirrored as finalized, ageing; one whose goodbye
            # was lost is reported as gone (never as a live "inactive" recorder).
            gone = (pb.NODE_STATE_FINALIZED, pb.NODE_STATE_UNSPECIFIED)
            self.wait_for(lambda: st.lab("viewer").recorder_status().state in gone, 10,
                          "a stopped recorder still reported as running")
            last = st.lab("viewer").recorder_status()
            self.assertGreater(last.age_s, 1.0)
            if last.state == pb.NODE_STATE_UNSPECIFIED:
                self.assertGreater(last.age_s, 3.0, last.reason)
                self.assertIn("killed or cut off", last.reason)
        finally:
            st.start_recorder(wait=True)  # its status mirrored by the gateway, live (inactive: idle)


if __name__ == "__main__":
    unittest.main()


class Abuse(StackCase):
    """The gateway under abuse (issue 18): wrong tokens, deadlines too short, a killed loop."""
    LOCKOUT_S = 4
    gateway_args = ("--auth-failures", "20", "--auth-lockout-s", str(LOCKOUT_S))

    def test_wrong_tokens_lock_the_host_out_and_every_refusal_is_audited(self):
        self.release_all()
        op = self.stack.lab("op1")
        code_of(lambda: op.freeze(request_id="abuse-before-1"))  # a real entry that must survive
        bad = Lab(self.stack.server, token="e" * 64, ca=self.stack.path("pki", "ca.pem"))
        codes = [code_of(bad.status) for _ in range(1000)]
        self.assertTrue(all(c == grpc.StatusCode.UNAUTHENTICATED for c, _ in codes))
        self.assertTrue(all("locked out" not in why for _, why in codes[:19]), codes[:19])
        self.assertIn("locked out", codes[19][1])  # the 20th failure starts the lockout
        self.assertTrue(all("locked out" in why for _, why in codes[20:]))
        # During the lockout a valid token from the same host is refused too: guessing cannot go on.
        code, why = code_of(self.admin.status)
        self.assertEqual(code, grpc.StatusCode.UNAUTHENTICATED)
        self.assertIn("locked out", why)
        wait_for("the lockout to end (%s s)" % self.LOCKOUT_S, lambda: code_of(self.admin.status)[0] == grpc.StatusCode.OK,
                 self.LOCKOUT_S + 10, seen=lambda: code_of(self.admin.status))
        out = subprocess.run([os.path.join(BIN, "mrac"), "ctl", "--timeout", "2", "audit"], env=self.stack.env,
                             capture_output=True, text=True, timeout=60).stdout
        entries = [json.loads(line) for line in out.splitlines()]
        self.assertIn("abuse-before-1", [e["request_id"] for e in entries], "the flood pushed real entries out")
        unauth = [e for e in entries if e["code"] == "UNAUTHENTICATED"]
        self.assertLessEqual(len(unauth), 10, "unauthenticated calls fill the DDS audit history")
        self.assertTrue(any("locked out" in e["detail"] for e in unauth), unauth)
        # Every refusal is in the gateway's audit log, reads too.
        with open(os.path.join(self.stack.stack_dir, "logs", "gateway.log"), errors="replace") as f:
            log = f.read()
        self.assertGreaterEqual(log.count("result=UNAUTHENTICATED"), 1000)

    def test_a_retry_after_the_deadline_gets_the_first_calls_result(self):
        self.release_all()
        op = self.stack.lab("op1")
        with op.lease():
            before = len(op.list_runs())
            req = pb.StartRunRequest(spec=pb.RunSpec(preset="payload-step", duration_s=1), request_id="late-start-1")
            try:
                op.stub.StartRun(req, metadata=op._md, timeout=0.007)
            except grpc.RpcError as e:
                self.assertEqual(e.code(), grpc.StatusCode.DEADLINE_EXCEEDED)
            again = op.start_run("payload-step", duration_s=1, request_id="late-start-1")
            done = op.wait(again, stall_s=60)
            self.assertEqual(done.summary.end, pb.RUN_END_COMPLETED)
            self.assertEqual(len(op.list_runs()), before + 1, "the retry executed the start a second time")

    def test_a_run_whose_loop_is_killed_is_lost_and_a_restarted_loop_runs_at_once(self):
        self.release_all()
        st = self.stack
        op = st.lab("op1")
        with op.lease():
            run = op.start_run("payload-step", duration_s=60)
            wait_for("run %d active" % run.run_id, lambda: op.status().run_id == run.run_id and op.status().run_active, 30,
                     seen=lambda: "run %d, active %s" % (op.status().run_id, op.status().run_active))
            st.kill("loop")
            done = op.wait(run, stall_s=60)
            self.assertEqual(done.summary.end, pb.RUN_END_LOST)
            self.assertIn("loop", done.summary.reason)
            st.start_loop(wait=True)  # until the gateway serves again
            nxt = op.start_run("payload-step", duration_s=1)
            self.assertEqual(op.wait(nxt, stall_s=60).summary.end, pb.RUN_END_COMPLETED)

    def test_design_queries_are_admitted_with_bounded_concurrency(self):
        # 13 x 26 x 13 = 4394 triples: seconds each, on the gateway's one SCHED_IDLE worker.
        req = pb.SearchDesignGridRequest(fl=pb.GridAxis(lo_hz=300, hi_hz=1500, step_hz=100))
        viewer = self.stack.lab("viewer")
        results = [None] * 8

        def one(i):
            # 20 s: what is judged is admission (answered or waiting at the deadline, against
            # refused at once), not the answer (300 s made this the suite's longest wait under load).
            results[i] = code_of(lambda: viewer.stub.SearchDesignGrid(req, metadata=viewer._md, timeout=20))

        threads = [threading.Thread(target=one, args=(i,)) for i in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        # Admitted: answered, or (on a machine with no idle CPU: the worker is SCHED_IDLE and
        # never takes the CPU from anything else) still waiting at the deadline. That the
        # worker answers is Gateway.EndToEnd's test_grid_search_chooses_table_ii.
        admitted = [r for r in results if r[0] in (grpc.StatusCode.OK, grpc.StatusCode.DEADLINE_EXCEEDED)]
        busy = [r for r in results if r[0] == grpc.StatusCode.RESOURCE_EXHAUSTED]
        self.assertEqual(len(admitted) + len(busy), 8, results)
        self.assertLessEqual(len(admitted), 4, "more design queries admitted than 1 running + 3 waiting")
        self.assertGreaterEqual(len(busy), 4, results)
        self.assertTrue(all("design queries" in why for _, why in busy), busy)
        self.assertIn("design queries on 1 thread(s) at SCHED_IDLE", self.stack.log("gateway"))

    def test_an_unsafe_configuration_is_the_admins_audited_and_shown_in_status(self):
        self.release_all()
        with open(self.stack.config) as f:
            mine = f.read()
        unsafe = mine.replace("loop: {clock: lockstep, daq: twin", "loop: {clock: lockstep, daq: twin, safe_u: 5, guard: {max_error_um: 0}", 1)
        self.assertNotEqual(unsafe, mine, "the stack's configuration has no such loop line")
        op = self.stack.lab("op1")
        self.assertEqual(code_of(lambda: op.apply(unsafe))[0], grpc.StatusCode.PERMISSION_DENIED)
        with self.admin.lease():
            applied = self.admin.apply(unsafe, request_id="unsafe-config-1")
            # The configuration in force reaches the gateway on DDS.
            wait_for("configuration %d in force" % applied.result.config_id,
                     lambda: self.admin.status().config_id == applied.result.config_id, 20,
                     seen=lambda: "configuration %d" % self.admin.status().config_id)
            shown = list(self.admin.status().unsafe)
            self.assertTrue(any("loop.safe_u = 5" in u for u in shown), shown)
            self.assertTrue(any("loop.guard.max_error_um = 0" in u for u in shown), shown)
            text = self.stack.mrac("status").stdout
            self.assertIn("UNSAFE", text)
            again = self.admin.apply(self.stack.config)  # the stack's own again
            wait_for("configuration %d in force" % again.result.config_id,
                     lambda: self.admin.status().config_id == again.result.config_id, 20,
                     seen=lambda: "configuration %d" % self.admin.status().config_id)
            self.assertEqual(list(self.admin.status().unsafe), [])
        out = subprocess.run([os.path.join(BIN, "mrac"), "ctl", "--timeout", "2", "audit"], env=self.stack.env,
                             capture_output=True, text=True, timeout=60).stdout
        entries = {e["request_id"]: e for e in map(json.loads, out.splitlines())}
        self.assertIn("UNSAFE", entries["unsafe-config-1"]["detail"])
        self.assertIn("loop.safe_u", entries["unsafe-config-1"]["detail"])

    def test_insecure_is_refused_unless_the_address_is_a_loopback_one(self):
        for listen in ("127.example.invalid:0", "0.0.0.0:0", "198.18.0.1:0", "localhost.example:0"):
            p = subprocess.run([os.path.join(BIN, "mrac-gateway"), "--insecure", "--listen", listen, "--tokens",
                                self.stack.path("tokens", "tokens")], env=self.stack.env, capture_output=True,
                               text=True, timeout=60)
            self.assertEqual(p.returncode, 2, (listen, p.stdout, p.stderr))
            self.assertIn("loopback", p.stdout + p.stderr, listen)

    def test_zz_a_killed_recorder_is_reported_gone_not_active(self):
        st = self.stack
        lab = st.lab("viewer")
        self.assertNotIn("/", lab.stub.GetRecorderStatus(pb.GetRecorderStatusRequest(), metadata=lab._md,
                                                            timeout=10).directory, "a server path is shown")
        st.kill("recorder")
        seen = []

        def unknown():
            seen[:] = [lab.stub.GetRecorderStatus(pb.GetRecorderStatusRequest(), metadata=lab._md, timeout=10)]
            return seen[0].state == pb.NODE_STATE_UNSPECIFIED
        wait_for("the killed recorder no longer reported", unknown, 30, seen=lambda: seen[0].state if seen else None)
        r = seen[0]
        self.assertIn("killed or cut off", r.reason)
        st.start_recorder()

