"""mrac-gateway's web panel (services/gateway/web_panel.hpp, docs/web.md) on a real stack: a
browser that is not ours (Debian's Chromium, headless, puppeteer-core from the pinned packages:
tests/support/web_panel) opens it as a viewer during a run and as an operator; HTTPS requests
check the panel's security. Run by ctest as Gateway.WebPanel."""
import http.client
import json
import os
import socket
import ssl
import subprocess
import sys
import threading
import time
import unittest

from stack import Stack, wait_for
from test_gateway import StackCase, code_of, pb  # noqa: F401

NPM = os.environ.get("NANOMRAC_NPM_DIR", "")
SUPPORT = os.path.join(os.environ.get("NANOMRAC_SOURCE_DIR", ""), "tests", "support")
CHECK = os.path.join(SUPPORT, "web_panel", "panel_check.cjs")


class WebPanel(StackCase):
    recorder = True

    @classmethod
    def setUpClass(cls):
        cls.stack = Stack()
        port_file = cls.stack.path("web-port")
        try:
            cls.stack.up(recorder=cls.recorder,
                         gateway_args=("--web-listen", "127.0.0.1:0", "--web-port-file", port_file, "--foxglove"))
            wait_for("the web panel's port file", lambda: os.path.exists(port_file), 30)
            with open(port_file) as f:
                cls.web_port = int(f.read())
        except BaseException:
            cls.stack.close()
            raise
        cls.admin = cls.stack.lab("admin")
        cls.url = "https://127.0.0.1:%d" % cls.web_port

    # ---------------------------------------------------------------- helpers
    def https(self, method, path, body=None, headers=None, cookie=None):
        ctx = ssl.create_default_context(cafile=self.stack.path("pki", "ca.pem"))
        c = http.client.HTTPSConnection("127.0.0.1", self.web_port, context=ctx, timeout=30)
        h = dict(headers or {})
        if cookie:
            h["Cookie"] = cookie
        if body is not None and not isinstance(body, (bytes, str)):
            body = json.dumps(body)
            h.setdefault("Content-Type", "application/json")
        c.request(method, path, body=body, headers=h)
        r = c.getresponse()
        data = r.read()
        c.close()
        return r.status, dict(r.getheaders()), data

    def login(self, who):
        st, h, data = self.https("POST", "/api/login", {"token": self.stack.token(who)},
                                 headers={"X-Requested-With": "nanomrac"})
        self.assertEqual(st, 200, data)
        cookie = h["Set-Cookie"]
        for attr in ("HttpOnly", "Secure", "SameSite=Strict"):
            self.assertIn(attr, cookie)
        self.assertNotIn(self.stack.token(who), cookie, "the session id is not the token")
        return cookie.split(";")[0]

    def call(self, cookie, method, body):
        st, _, data = self.https("POST", "/api/v1/" + method, body, headers={"X-Requested-With": "nanomrac"},
                                 cookie=cookie)
        return st, json.loads(data or b"{}")

    def browser(self, *args):
        self.assertTrue(os.path.isdir(os.path.join(NPM, "web_panel", "node_modules", "puppeteer-core")),
                        "puppeteer-core is not installed in %s (deploy/nanomrac.sh test installs it)" % NPM)
        out = self.stack.path("browser-%s-%d.json" % (args[0], time.monotonic_ns()))
        env = dict(os.environ, NODE_PATH=os.path.join(NPM, "web_panel", "node_modules"),
                   NANOMRAC_WEB_TOKEN=self.stack.token(args[1]))
        p = subprocess.run(["node", CHECK, args[0], self.url, "-", out] + list(args[2:]),
                           env=env, capture_output=True, text=True, timeout=240)
        self.assertTrue(os.path.exists(out), "the browser wrote nothing: %s %s" % (p.stdout[-2000:], p.stderr[-2000:]))
        with open(out) as f:
            r = json.load(f)
        self.assertNotIn("error", r, r.get("error", "") + "\n" + p.stderr[-2000:])
        return r

    # ---------------------------------------------------------------- tests
    def test_a_viewer_sees_the_run_and_an_operator_starts_one(self):
        lab = self.stack.lab("op1")
        with lab.lease(ttl_s=120):
            run = lab.start_run("payload-step", duration_s=120.0)
        # Every sample of the run, streamed from its start while the browser looks at it.
        got = {}
        reader = threading.Thread(target=lambda: got.update(self.admin.samples(run)), daemon=True)
        reader.start()
        shot = os.path.join(self.stack.dir, "panel-viewer.png")
        try:
            v = self.browser("viewer", "viewer", shot)
        finally:
            with lab.lease(ttl_s=30):
                try:
                    lab.stop_run(run)
                except Exception:  # noqa: BLE001 (it may have ended)
                    pass
        self.assertEqual(v["redirected_to"], "/login", "no session: the login page first")
        self.assertEqual(v["me"], "viewer (viewer)")
        self.assertFalse(v["controls_shown"], "a viewer's page has no controls")
        self.assertEqual(v["run"], run.run_id)
        self.assertGreater(v["envelopes"][-1][0], v["first_last_k"], "the plotted data advanced")
        self.assertGreater(len(v["plotted"]), 100)
        self.assertGreater(len(v["estimates"]), 0)
        self.assertGreater(os.path.getsize(shot), 10000)
        # What the page plotted equals the run's samples at the same k: each drawn column is the
        # min and the max of r, y, y_m and e over its samples.
        lab.wait(run, stall_s=120)
        reader.join(60)
        self.assertIn("k", got, "the run's samples were not streamed")
        self.assertEqual(got["gaps"], [])
        import numpy as np
        k = got["k"].astype(np.int64)
        index = {int(kk): i for i, kk in enumerate(k)}
        chans = [got["r"], got["y"], got["y_m"], got["y"] - got["y_m"]]
        def compare(columns):
            checked = 0
            for col in columns:
                if col["k0"] not in index or col["k1"] - 1 not in index:
                    continue
                i0, i1 = index[col["k0"]], index[col["k1"] - 1] + 1
                for ch in range(4):
                    self.assertEqual(col["lo"][ch], float(np.min(chans[ch][i0:i1])), (col["k0"], ch))
                    self.assertEqual(col["hi"][ch], float(np.max(chans[ch][i0:i1])), (col["k0"], ch))
                checked += 1
            return checked
        checked = compare(v["plotted"])
        self.assertGreater(checked, 100, "columns compared with the run's samples")
        # A 1 s window: the server's finer envelopes (a divisor of a block's 200 samples no wider
        # than a column), every column still the exact extremes of its samples.
        widths = [c["k1"] - c["k0"] for c in v["plotted_fine"]]
        self.assertGreater(v["bin"], 0)
        self.assertLess(v["bin"], 200)
        self.assertEqual(200 % v["bin"], 0)
        self.assertLessEqual(max(widths), 2 * v["bin"], "a 1 s window's columns are not finer than a block")
        checked_fine = compare(v["plotted_fine"])
        self.assertGreater(checked_fine, 100, "fine columns compared with the run's samples")
        sys.stderr.write("[test] the viewer's panel: %d columns drawn, %d equal to the run's samples (min and max of "
                         "r, y, y_m, e), %d frames/s, %d estimates; a 1 s window: bins of %d samples, %d columns "
                         "equal; latency to the plot %s\n" % (len(v["plotted"]), checked, v["fps"], len(v["estimates"]),
                                                               v["bin"], checked_fine, v["latency"]))
        # The viewer's control, made by the page anyway, refused by the server, its reason shown.
        self.assertIn("PERMISSION_DENIED", v["refusal"])
        self.assertIn("'viewer' has the role viewer; this call needs operator", v["refusal"])
        # It redraws as the data comes (the rate itself, >= 20 frames/s, is a benchmark's:
        # tests/bench/web_panel_bench.sh; next to the parallel suite headless Chromium drew 10).
        self.assertGreater(v["fps"], 0)
        self.assertGreater(v["draws"], 10)
        # An operator starts a run from the page: it happens.
        before = {r.run_id for r in self.admin.list_runs()}
        o = self.browser("operator", "op1", os.path.join(self.stack.dir, "panel-operator.png"), "stationary-1", "0.5")
        self.assertTrue(o["controls_shown"])
        self.assertIn("StartRun: done", o["message"])
        self.assertNotIn(o["run"], before)
        done = self.admin.wait(pb.Run(run_id=o["run"], name="runs/%d" % o["run"]), stall_s=120)
        self.assertEqual(done.summary.end, pb.RUN_END_COMPLETED, done.summary.reason)
        self.assertEqual(done.spec.preset, "stationary-1")

    def test_no_page_without_tls_and_a_session(self):
        st, h, _ = self.https("GET", "/")
        self.assertEqual(st, 302)
        self.assertEqual(h["Location"], "/login")
        st, _, data = self.https("GET", "/login")
        self.assertEqual(st, 200)
        self.assertIn(b"<form id=\"login\"", data)
        for path in ("/api/me", "/assets/panel.js", "/api/recordings/x.mcap"):
            st, _, data = self.https("GET", path)
            self.assertEqual(st, 401, path)
            self.assertIn(b"no session", data)
        # A wrong token: refused, and never echoed.
        st, _, data = self.https("POST", "/api/login", {"token": "not-a-token-1234"},
                                 headers={"X-Requested-With": "nanomrac"})
        self.assertEqual(st, 401)
        self.assertIn(b"unknown token", data)
        self.assertNotIn(b"not-a-token-1234", data)
        # Plaintext HTTP on the panel's port: no page.
        s = socket.create_connection(("127.0.0.1", self.web_port), timeout=10)
        s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        s.settimeout(10)
        try:
            reply = s.recv(4096)
        except (ConnectionResetError, socket.timeout):
            reply = b""
        s.close()
        self.assertNotIn(b"<form", reply)
        self.assertFalse(reply.startswith(b"HTTP/1.1 200"), reply[:200])
        # A session: the same rules as the gRPC API (role, lease, every field checked).
        viewer = self.login("viewer")
        st, j = self.call(viewer, "StartRun", {"request_id": "w1", "spec": {"preset": "stationary-1"}})
        self.assertEqual((st, j["code"]), (403, "PERMISSION_DENIED"))
        st, _, data = self.https("POST", "/api/v1/GetStatus", {}, cookie=viewer)
        self.assertEqual(st, 403, "a POST without X-Requested-With (a cross-site form) is refused")
        self.assertIn(b"X-Requested-With", data)
        st, j = self.call(viewer, "GetStatus", {})
        self.assertEqual(st, 200)
        self.assertIn("state", j)
        st, j = self.call(viewer, "NoSuchMethod", {})
        self.assertEqual(st, 404)
        st, j = self.call(viewer, "GetStatus", {"bogus_field": 1})
        self.assertEqual((st, j["code"]), (400, "INVALID_ARGUMENT"))
        operator = self.login("op1")
        st, j = self.call(operator, "StartRun", {"request_id": "w2", "spec": {"preset": "stationary-1"}})
        self.assertEqual(st, 409, j)  # no lease: as the gRPC API says it
        self.assertIn("lease", j["message"])
        st, lease = self.call(operator, "AcquireLease", {"ttl_s": 30})
        self.assertEqual(st, 200, lease)
        try:
            st, j = self.call(operator, "StartRun", {"request_id": "w3", "spec": {"preset": "stationary-1",
                                                                                 "reference": "REFERENCE_RASTER",
                                                                                 "pixels": 5000}})
            self.assertEqual((st, j["code"]), (400, "INVALID_ARGUMENT"))
            self.assertIn("pixels = 5000 is out of range [2, 1024]", j["message"])
        finally:
            self.call(operator, "ReleaseLease", {"lease_id": lease["lease_id"]})
        # A WebSocket from another site's page is refused (its Origin), one of this host's taken.
        for origin, want in (("https://evil.example", False), ("https://127.0.0.1:%d" % self.web_port, True)):
            self.assertEqual(self.websocket_accepted(viewer, origin), want, origin)
        # A live message with a bad value: an error frame that names it.
        for message, want in (({"bin": 7}, "bin = 7: not 0 or a divisor of a block's 200 samples"),
                              ({"axis": 5}, "axis = 5 is out of range [0, 2]"),
                              ({"live": "yes"}, "live = \"yes\": not true or false")):
            self.assertIn(want, self.live_error(viewer, message), message)
        # Logged out: the session is gone.
        st, _, _ = self.https("POST", "/api/logout", b"", headers={"X-Requested-With": "nanomrac"}, cookie=viewer)
        self.assertEqual(st, 200)
        st, _, _ = self.https("GET", "/api/me", cookie=viewer)
        self.assertEqual(st, 401)
        # No token in the gateway's log, whatever was done above.
        log = self.stack.log("gateway", tail=10 ** 7)
        for who in ("viewer", "op1", "admin"):
            self.assertNotIn(self.stack.token(who), log)

    def test_a_foxglove_client_decodes_the_run_as_its_recording(self):
        # Foxglove's own client (@foxglove/ws-protocol) subscribes to the samples, the estimates
        # and the summaries during a run and decodes them with the schemas the gateway
        # advertises; what it decodes equals the run's recording as Foxglove's MCAP reader reads
        # it (tests/support/mcap_reader), sample for sample.
        for pkg in ("foxglove_client", "mcap_reader"):
            self.assertTrue(os.path.isdir(os.path.join(NPM, pkg, "node_modules")),
                            "%s is not installed in %s (deploy/nanomrac.sh test installs it)" % (pkg, NPM))
        out, ready = self.stack.path("foxglove.json"), self.stack.path("foxglove.ready")
        env = dict(os.environ, NODE_PATH=os.path.join(NPM, "foxglove_client", "node_modules"),
                   NANOMRAC_WEB_TOKEN=self.stack.token("viewer"))
        log_path = self.stack.path("foxglove.log")
        # Ready once the loop's and the estimator's status came through the bridge (its participant's discovery and,
        # secured, its handshakes done). Fast DDS 2.9 can leave a secured pair that never
        # authenticates (docs/security.md): a client not ready within 60 s leaves (the bridge's
        # participant goes with its last client) and comes again, to a new participant, twice.
        # Foxglove's own apps send no header: the client connects as they do, to the URL of a
        # ticket the panel's session asked for (no token in it; it opens one connection).
        viewer = self.login("viewer")
        for attempt in range(3):
            st, _, data = self.https("POST", "/api/foxglove-ticket", b"", headers={"X-Requested-With": "nanomrac"},
                                     cookie=viewer)
            self.assertEqual(st, 200, data)
            ticket = json.loads(data)
            self.assertEqual(ticket["url"], "wss://127.0.0.1:%d/foxglove?ticket=%s" % (self.web_port, ticket["ticket"]))
            self.assertNotIn(self.stack.token("viewer"), ticket["url"])
            with open(log_path, "w") as log:
                client = subprocess.Popen(["node", os.path.join(SUPPORT, "foxglove_client", "client.cjs"),
                                           ticket["url"], self.stack.path("pki", "ca.pem"), "", out, ready, "240"],
                                          env=env, stdout=log, stderr=log)
            stopped = self.stack.log("gateway").count("the Foxglove bridge stopped")
            try:
                wait_for("the Foxglove client hearing the loop and the estimator", lambda: os.path.exists(ready) or client.poll() is not None, 60)
                break
            except AssertionError:
                client.kill()
                client.wait()
                if attempt == 2:
                    raise
                sys.stderr.write("[test] the Foxglove client heard no loop or estimator within 60 s: connecting again\n")
                # Its bridge gone with it (its last client), so that the next one gets a new participant.
                wait_for("the gateway's Foxglove bridge stopping", lambda: self.stack.log("gateway").count(
                    "the Foxglove bridge stopped") > stopped, 30)
        try:
            with open(log_path) as log:
                self.assertIsNone(client.poll(), log.read())
            # The ticket opened that one connection: used again, or made up, or none: refused.
            for query in ("?ticket=" + ticket["ticket"], "?ticket=" + "0" * 32, ""):
                self.assertFalse(self.websocket_accepted(None, None, "/foxglove" + query, "foxglove.websocket.v1"), query)
            lab = self.stack.lab("op1")
            with lab.lease(ttl_s=120):
                run = lab.start_run("payload-step", duration_s=1.0, change_time_s=0.5)
            done = lab.wait(run, stall_s=120)
            self.assertEqual(done.summary.end, pb.RUN_END_COMPLETED, done.summary.reason)
            client.wait(timeout=240)
        finally:
            if client.poll() is None:
                client.kill()
                client.wait()
        with open(out) as f:
            r = json.load(f)
        self.assertNotIn("error", r, r.get("error"))
        channels = {c["topic"]: c for c in r["channels"]}
        for c in r["channels"]:
            self.assertEqual((c["encoding"], c["schemaEncoding"]), ("cdr", "omgidl"), c["topic"])
        self.assertEqual(channels["nanomrac/samples"]["schemaName"], "nanomrac::msg::SampleBlock")
        self.assertNotIn("nanomrac/daq/sample", channels, "the DAQ's own link is not advertised")
        self.assertEqual(r["run"], run.run_id)
        self.assertEqual(r["summary"]["run"], run.run_id)
        self.assertGreater(len(r["estimates"]), 0, {k: v for k, v in r.items() if k not in ("samples", "channels")})
        # The run's recording, once the recorder has closed it.
        def recording():
            for rec in self.admin.recordings():
                if rec.run_id == run.run_id and rec.complete:
                    return rec
            return None
        wait_for("the run's recording complete", lambda: recording() is not None, 60)
        path = os.path.join(self.stack.recordings, recording().file_name)
        read = subprocess.run(["node", os.path.join(SUPPORT, "mcap_reader", "read.cjs"), path], capture_output=True,
                              text=True, timeout=120,
                              env=dict(os.environ, NODE_PATH=os.path.join(NPM, "mcap_reader", "node_modules")))
        self.assertEqual(read.returncode, 0, read.stderr)
        standard = json.loads(read.stdout)
        self.assertEqual(standard["channels"]["nanomrac/samples"]["schema"], channels["nanomrac/samples"]["schemaName"])
        self.assertEqual(len(r["samples"]), done.summary.samples)
        self.assertEqual(r["samples"], standard["samples"], "the live samples, decoded, are the recording's")
        # The layout shipped for Foxglove (deploy/foxglove/nanomrac_layout.json) plots what is there.
        with open(os.path.join(os.environ["NANOMRAC_SOURCE_DIR"], "deploy", "foxglove", "nanomrac_layout.json")) as f:
            layout = json.load(f)
        for panel, cfg in layout["configById"].items():
            for p in cfg.get("paths", []):
                topic = p["value"].split("{")[0].split(".")[0]
                self.assertIn(topic[1:], channels, "%s: %s" % (panel, p["value"]))
                fields = p["value"].split(".")[1:]
                if topic == "/nanomrac/samples":
                    self.assertIn(fields[0].split("[")[0], r["fields"]["nanomrac/samples"], p["value"])
                if topic == "/nanomrac/theta_c":
                    self.assertIn(fields[1], r["fields"]["nanomrac/theta_c.slots"], p["value"])
        sys.stderr.write("[test] Foxglove's client decoded %d samples and %d estimates of %s, equal to its recording's\n"
                         % (len(r["samples"]), len(r["estimates"]), run.name))

    def live_error(self, cookie, message):
        """Sends `message` on /ws/live and returns the first error frame's message (RFC 6455 by hand)."""
        ctx = ssl.create_default_context(cafile=self.stack.path("pki", "ca.pem"))
        raw = socket.create_connection(("127.0.0.1", self.web_port), timeout=30)
        s = ctx.wrap_socket(raw, server_hostname="127.0.0.1")
        try:
            s.sendall(("GET /ws/live HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                       "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
                       "Origin: https://127.0.0.1:%d\r\nCookie: %s\r\n\r\n" % (self.web_port, self.web_port, cookie)).encode())
            buf = b""
            while b"\r\n\r\n" not in buf:
                buf += s.recv(4096)
            head, buf = buf.split(b"\r\n\r\n", 1)
            self.assertTrue(head.startswith(b"HTTP/1.1 101"), head)
            payload = json.dumps(message).encode()
            mask = os.urandom(4)
            s.sendall(bytes([0x81, 0x80 | len(payload)]) + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

            def take(n):
                nonlocal buf
                while len(buf) < n:
                    chunk = s.recv(65536)
                    self.assertTrue(chunk, "the connection closed")
                    buf += chunk
                out, buf = buf[:n], buf[n:]
                return out
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                b0, b1 = take(2)
                n = b1 & 0x7F
                if n == 126:
                    n = int.from_bytes(take(2), "big")
                elif n == 127:
                    n = int.from_bytes(take(8), "big")
                data = take(n)
                if b0 & 0x0F == 1 and b'"t":"error"' in data:
                    return json.loads(data.decode())["message"]
            self.fail("no error frame for %r within 30 s" % (message,))
        finally:
            s.close()

    def websocket_accepted(self, cookie, origin, path="/ws/live", protocol=None):
        ctx = ssl.create_default_context(cafile=self.stack.path("pki", "ca.pem"))
        raw = socket.create_connection(("127.0.0.1", self.web_port), timeout=10)
        s = ctx.wrap_socket(raw, server_hostname="127.0.0.1")
        extra = "".join("%s: %s\r\n" % (k, v) for k, v in (("Origin", origin), ("Cookie", cookie),
                                                             ("Sec-WebSocket-Protocol", protocol)) if v)
        s.sendall(("GET %s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n%s\r\n"
                   % (path, self.web_port, extra)).encode())
        try:
            reply = s.recv(4096)
        except (ConnectionResetError, socket.timeout, ssl.SSLError):
            reply = b""
        s.close()
        return reply.startswith(b"HTTP/1.1 101")


if __name__ == "__main__":
    unittest.main()
