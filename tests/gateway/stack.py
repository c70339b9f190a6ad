"""A private lab stack for the gateway tests: mrac-plant, mrac-estimator, mrac-loop,
mrac-recorder and mrac-gateway as real processes on loopback, on a DDS domain of their
own (secured with the suite's DDS PKI), the gateway on TLS (a CA made with deploy/make_certs.sh) with tokens from
deploy/make_tokens.sh, reading the recorder's directory (--recordings). Everything it
starts is stopped by pid, its folder removed."""
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

ROOT = os.environ.get("NANOMRAC_SOURCE_DIR") or os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
BIN = os.environ.get("NANOMRAC_BIN_DIR") or os.path.join(ROOT, "build", "bin")
# The suite's DDS PKI (made at build time, tests/CMakeLists.txt): the stack's DDS domain is
# secured with it, each service with its own identity, as the README's stack is.
PKI = os.environ.get("NANOMRAC_TEST_PKI") or os.path.join(os.path.dirname(BIN), "test-pki")
os.environ.setdefault("NANOMRAC_PYTHON_STUBS", os.path.join(os.path.dirname(BIN), "python"))
sys.path.insert(0, os.path.join(ROOT, "clients", "python"))
sys.path.insert(0, os.environ["NANOMRAC_PYTHON_STUBS"])

from nanomrac_lab import Lab, LabError  # noqa: E402

TOKENS = ("admin:admin", "op1:operator", "op2:operator", "viewer:viewer")

# A shortened payload-change experiment (Fig. 10): 3 s, payload at 1.5 s, lockstep.
SHORT_YAML = """experiment: {name: payload-step, duration: 3, change_time: 1.5}
estimator: {map_every: 40, theta_delay: 400}
twin: {mode: twin, seed: 1}
loop: {clock: lockstep, daq: dds}
"""


class Stack:
    def __init__(self, offset=0, config_yaml=SHORT_YAML):
        self.dir = tempfile.mkdtemp(prefix="nanomrac-gw-")
        self.domain = 20 + (os.getpid() * 7 + offset) % 70
        # NANOMRAC_TEST_DDS_OPEN=1: an open domain (to measure what security costs the suite,
        # docs/benchmarks.md; never what CI runs).
        self.secured = os.environ.get("NANOMRAC_TEST_DDS_OPEN") != "1"
        if self.secured and not os.path.isfile(os.path.join(PKI, "test", "cert.pem")):
            raise RuntimeError("no DDS PKI for the test stack at %s (the build makes it)" % PKI)
        # self.env is the tests' own (mrac ctl: the `test` identity, reads all, commands only).
        self.env = dict(os.environ, NANOMRAC_DOMAIN=str(self.domain),
                        NANOMRAC_DDS_PROFILES=os.path.join(ROOT, "deploy", "dds", "profiles.xml"))
        if self.secured:
            self.env["NANOMRAC_DDS_SECURITY"] = PKI + ":test"
        self.procs = {}
        self.config = self.path("short.yaml")
        with open(self.config, "w") as f:
            f.write(config_yaml)
        subprocess.run([os.path.join(ROOT, "deploy", "make_certs.sh"), self.path("pki"), "localhost", "127.0.0.1"],
                       check=True, stderr=subprocess.DEVNULL)
        subprocess.run([os.path.join(ROOT, "deploy", "make_tokens.sh"), self.path("tokens")] + list(TOKENS), check=True)
        self.port = None
        self.recordings = self.path("recordings")  # the recorder writes it, the gateway reads it

    def path(self, *p):
        return os.path.join(self.dir, *p)

    def token(self, name):
        with open(self.path("tokens", name + ".token")) as f:
            return f.read().strip()

    def start(self, name, args):
        with open(self.path(name + ".log"), "ab") as log:  # the child keeps its own descriptor
            env = dict(self.env, NANOMRAC_DDS_SECURITY=PKI + ":" + args[0][len("mrac-"):]) if self.secured else self.env
            self.procs[name] = subprocess.Popen([os.path.join(BIN, args[0])] + args[1:], env=env, stdout=log,
                                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        return self.procs[name]

    def start_services(self, recorder=True):
        self.start("plant", ["mrac-plant"])
        self.start("estimator", ["mrac-estimator"])
        if recorder:
            self.start_recorder()
        self.start_loop()

    def start_recorder(self):
        # --no-sync: no fdatasync per chunk on the test machine's disk (the files are the same).
        self.start("recorder", ["mrac-recorder", "--dir", self.recordings, "--no-sync"])

    def start_loop(self):
        self.start("loop", ["mrac-loop", "--config", self.config, "--configure"])

    def start_gateway(self, extra=(), port=None):
        port_file = self.path("port")
        if os.path.exists(port_file):
            os.remove(port_file)
        listen = "127.0.0.1:%d" % (port if port is not None else (self.port or 0))
        self.start("gateway", ["mrac-gateway", "--listen", listen, "--port-file", port_file,
                               "--tls-cert", self.path("pki", "server.pem"), "--tls-key", self.path("pki", "server.key"),
                               "--tokens", self.path("tokens", "tokens"), "--recordings", self.recordings]
                   + list(extra))
        end = time.monotonic() + 20
        while not os.path.exists(port_file):
            if self.procs["gateway"].poll() is not None or time.monotonic() > end:
                raise RuntimeError("mrac-gateway did not start:\n" + self.log("gateway"))
            time.sleep(0.05)
        with open(port_file) as f:
            self.port = int(f.read())
        return self.port

    @property
    def server(self):
        return "127.0.0.1:%d" % self.port

    def lab(self, who="admin", **kw):
        kw.setdefault("ca", self.path("pki", "ca.pem"))
        return Lab(self.server, token=self.token(who), **kw)

    def up(self, recorder=True, gateway_args=()):
        """The services and the gateway, started and awaited (the loop reachable, the
        recorder's status seen). A secured stack that is not up within 30 s is started
        again, once: Fast DDS 2.9 with security rarely leaves a pair of participants that
        never start talking (docs/security.md; tests/support/stage.hpp does the same)."""
        for attempt in range(2 if self.secured else 1):
            self.start_services(recorder=recorder)
            self.start_gateway(extra=gateway_args)
            try:
                self.wait_healthy(timeout=30 if attempt == 0 and self.secured else 60)
                if recorder:
                    self.wait_recorder(timeout=30 if attempt == 0 and self.secured else 60)
                return
            except (AssertionError, RuntimeError):
                if attempt == 1 or not self.secured:
                    raise
                sys.stderr.write("[test] the secured stack was not up within 30 s: starting it again\n")
                for name in list(self.procs):
                    self.kill(name, signal.SIGKILL)
                self.procs = {}

    @staticmethod
    def _until(probe, timeout):
        """Polls probe() -> (done, last) until done or the deadline; returns (done, last)."""
        end = time.monotonic() + timeout
        last = None
        while time.monotonic() < end:
            try:
                done, last = probe()
                if done:
                    return True, last
            except Exception as e:  # noqa: BLE001 - not up yet
                last = repr(e)
            time.sleep(0.05)
        return False, last

    def wait_recorder(self, timeout=30):
        """Until the gateway mirrors a live recorder's status (a secured recorder's first
        status arrives once its DDS handshakes are done, seconds after it started)."""
        lab = self.lab("viewer")
        inactive = Lab.__init__.__globals__["pb"].NODE_STATE_INACTIVE

        def probe():
            st = lab.recorder_status()
            return st.state == inactive, st
        done, last = self._until(probe, timeout)
        if not done:
            raise RuntimeError("the gateway saw no live mrac-recorder within %s s (last: %s):\n%s"
                               % (timeout, last, self.log("recorder")))

    def wait_healthy(self, want="SERVING", timeout=30):
        lab = self.lab("viewer")

        def probe():
            h = lab.health()
            return h == want, h
        done, last = self._until(probe, timeout)
        if not done:
            raise AssertionError("health is %s, not %s, after %s s\n%s" % (last, want, timeout, self.log("gateway")))
        return time.monotonic()

    def kill(self, name, sig=signal.SIGKILL):
        p = self.procs.get(name)
        if p and p.poll() is None:
            p.send_signal(sig)
            if sig in (signal.SIGKILL, signal.SIGTERM):
                p.wait(10)

    def log(self, name):
        try:
            with open(self.path(name + ".log"), errors="replace") as f:
                return f.read()[-3000:]
        except OSError:
            return ""

    def mrac(self, *args, who="admin", timeout=120):
        """Runs `mrac lab ...` against this stack; returns the CompletedProcess."""
        cmd = [os.path.join(BIN, "mrac"), "lab", "--server", self.server, "--ca", self.path("pki", "ca.pem"),
               "--token-file", self.path("tokens", who + ".token")] + list(args)
        return subprocess.run(cmd, env=self.env, capture_output=True, text=True, timeout=timeout)

    def close(self):
        for name in list(self.procs):
            self.kill(name, signal.SIGTERM) if self.procs[name].poll() is None else None
        for p in self.procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        shutil.rmtree(self.dir, ignore_errors=True)


def offline(config_path, env):
    """`mrac sim --config` of the same file, as JSON."""
    import json
    out = subprocess.run([os.path.join(BIN, "mrac"), "sim", "--config", config_path, "--json", "--no-progress"],
                         env=env, capture_output=True, text=True, check=True, timeout=300)
    return json.loads(out.stdout)


class CpuLoad:
    """Busy processes beside a test (started and ended by it)."""

    def __init__(self, n=2):
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]

    def close(self):
        for p in self.procs:
            p.kill()
            p.wait()
