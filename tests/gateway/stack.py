"""A private lab stack for the gateway tests: mrac-plant, mrac-estimator, mrac-loop,
mrac-recorder and mrac-gateway as real processes on loopback, on a DDS domain of their
own (secured with the suite's DDS PKI), the gateway on TLS (a CA made with deploy/make_certs.sh) with tokens from
deploy/make_tokens.sh, reading the recorder's directory (--recordings). The stack is
`mrac stack`'s (up, start, kill, down: the launcher deploy/lab.sh and deploy/launch.sh use
too); close() takes it down, checks nothing is left and removes its folder."""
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

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "support"))
from waiting import wait_for  # noqa: E402,F401 - the tests' one way to wait

TOKENS = ("admin:admin", "op1:operator", "op2:operator", "viewer:viewer")

# A shortened payload-change experiment (Fig. 10): 1 s, payload at 0.5 s, lockstep, on the
# loop's own twin (daq: twin). These tests are the gateway's: the DAQ over DDS (a round trip
# per sample, 40 000 a second) is the services' tests' subject (test_services.cpp,
# test_recorder.cpp, tests/deploy/*), and here it made the runs most of the suite's CPU time.
# The estimator is still a service on DDS (theta_c in lockstep, every 40 samples); virtual
# time, so it is declared lost only after 10 s without theta_c, the longest a safe
# configuration allows (beside the parallel suite and two busy loops an estimator stalled past
# the default 3 s and a run counted a loss).
SHORT_YAML = """experiment: {name: payload-step, duration: 1, change_time: 0.5}
estimator: {map_every: 40, theta_delay: 400}
twin: {mode: twin, seed: 1}
loop: {clock: lockstep, daq: twin, estimator_timeout_ms: 10000}
"""


def lease_domain():
    """A DDS domain id from the machine's registry (`mrac stack domain`,
    common/stack/registry.hpp): no other stack running at once is on it. Returns (id, the
    helper holding it); the lease ends when the helper's stdin closes (close_lease, or this
    process's end, however it ends)."""
    p = subprocess.Popen([os.path.join(BIN, "mrac"), "stack", "domain"], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline().strip()
    if not line.isdigit():
        p.kill()
        raise RuntimeError("no DDS domain lease: %s" % (line or p.stderr.read().strip()))
    return int(line), p


def close_lease(p):
    p.stdin.close()
    p.wait(10)


class Stack:
    def __init__(self, config_yaml=SHORT_YAML):
        self.dir = tempfile.mkdtemp(prefix="nanomrac-gw-")
        self.domain, self._lease = lease_domain()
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
        self.stack_dir = self.path("stack")  # mrac stack's: logs/, pids, port
        self.services = []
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

    def _stack(self, *args, timeout=180):
        """`mrac stack ARGS` on this stack's folder (the launcher every stack uses:
        clients/mrac/stack_command.hpp); the CompletedProcess."""
        cmd = [os.path.join(BIN, "mrac"), "stack"] + list(args[:1]) + ["--dir", self.stack_dir] + list(args[1:])
        return subprocess.run(cmd, env=self.env, capture_output=True, text=True, timeout=timeout)

    def start_stack(self, recorder=True, gateway_args=()):
        """The services and the gateway, started by `mrac stack up` and awaited by the
        services' own word (they answer commands, the loop has its plant and its estimator,
        the gateway wrote its port file; a secured stack not up within half the timeout is
        started again, once, by mrac stack itself)."""
        self.services = ["plant", "estimator"] + (["recorder"] if recorder else []) + ["loop", "gateway"]
        args = ["up", "--services", ",".join(self.services), "--config", self.config, "--configure",
                "--domain", str(self.domain), "--listen", "127.0.0.1:0",
                "--tls-cert", self.path("pki", "server.pem"), "--tls-key", self.path("pki", "server.key"),
                "--tokens", self.path("tokens", "tokens"), "--recordings", self.recordings,
                # Secured: started again after 30 s if not up, then 60 s more.
                "--timeout", "60"]
        if self.secured:
            args += ["--dds-pki", PKI]
        if recorder:
            # --no-sync: no fdatasync per chunk on the test machine's disk (the files are the same).
            args += ["--arg", "recorder:--no-sync"]
        for a in gateway_args:
            args += ["--arg", "gateway:" + a]
        r = self._stack(*args)
        if r.returncode != 0:
            raise RuntimeError("mrac stack up failed (exit %d):\n%s" % (r.returncode, r.stderr[-4000:]))
        if "not up within" in r.stderr:  # said, not hidden: what was not up the first time
            sys.stderr.write("[test] " + r.stderr[-2000:])
        self._read_port()

    def _read_port(self, timeout=60):
        port_file = os.path.join(self.stack_dir, "port")
        wait_for("mrac-gateway's port file", lambda: os.path.exists(port_file), timeout,
                 seen=lambda: self.log("gateway", tail=3000))
        with open(port_file) as f:
            self.port = int(f.read())
        return self.port

    def start(self, name, args=(), listen=None):
        """Starts service NAME of the stack again (it must have ended: kill() it first)."""
        cmd = ["start", name] + (["--listen", listen] if listen else [])
        for a in args:
            cmd += ["--arg", name + ":" + a]
        r = self._stack(*cmd)
        if r.returncode != 0:
            raise RuntimeError("mrac stack start %s failed (exit %d): %s" % (name, r.returncode, r.stderr.strip()))
        return int(r.stdout.strip())

    def _start_until(self, name, args, ready):
        """Starts service NAME again and waits for ready(timeout) (raising AssertionError when
        not). Secured, one not ready within 30 s is started again, twice at most (Fast DDS 2.9's
        secured pair that never authenticates: as nt::Daemons::start_estimator)."""
        starts = 3 if self.secured else 1
        for n in range(starts):
            pid = self.start(name, args)
            try:
                ready(30 if n + 1 < starts else 60)
                return pid
            except AssertionError as e:
                if n + 1 == starts:
                    raise
                sys.stderr.write("[test] %s\n[test] starting the %s again\n" % (str(e)[:400], name))
                self.kill(name, signal.SIGTERM)

    def start_recorder(self, wait=False):
        """The recorder again; with `wait`, until the gateway mirrors it live (_start_until)."""
        if not wait:
            return self.start("recorder", ["--no-sync"])
        return self._start_until("recorder", ["--no-sync"], lambda t: self.wait_recorder(timeout=t))

    def start_loop(self, wait=False):
        """The loop again; with `wait`, until the gateway serves (it has the loop: _start_until)."""
        if not wait:
            return self.start("loop")
        return self._start_until("loop", [], lambda t: self.wait_healthy("SERVING", timeout=t))

    def start_gateway(self, extra=(), port=None, wait=False):
        """The gateway again; on `port` (default: the one it had), with `extra` arguments; with
        `wait`, until it serves: secured, one not serving within 30 s is started again, twice
        at most (Fast DDS 2.9's secured pair that never authenticates: a fresh suite beside two
        busy loops saw a restarted gateway's participant discover the loop's and never
        authenticate it, as _start_until's services)."""
        listen = "127.0.0.1:%d" % (port if port is not None else (self.port or 0))
        starts = 3 if wait and self.secured else 1
        for n in range(starts):
            self.start("gateway", extra, listen=listen)
            p = self._read_port()
            if not wait:
                return p
            try:
                self.wait_healthy(timeout=30 if n + 1 < starts else 60)
                return p
            except AssertionError as e:
                if n + 1 == starts:
                    raise
                sys.stderr.write("[test] %s\n[test] starting the gateway again\n" % str(e)[:400])
                self.kill("gateway")

    @property
    def server(self):
        return "127.0.0.1:%d" % self.port

    def lab(self, who="admin", **kw):
        kw.setdefault("ca", self.path("pki", "ca.pem"))
        return Lab(self.server, token=self.token(who), **kw)

    def up(self, recorder=True, gateway_args=(), healthy=True):
        """The stack (start_stack), and the gateway serving with the recorder's status seen
        (healthy=False: not awaited through the gateway, for a test whose gateway refuses
        this Lab's calls). The gateway is one more DDS participant that discovers the loop on
        its own: Fast DDS 2.9 with security now and then leaves a pair of participants that
        never start talking (docs/security.md; CI saw a gateway not serve after 30 s, then
        after 60 s with the whole stack started again). A secured gateway that does not serve
        within 30 s is started again alone (a new participant, new handshakes: seconds, not a
        new stack), twice; then the whole stack once more."""
        for attempt in range(2 if self.secured else 1):
            self.start_stack(recorder=recorder, gateway_args=gateway_args)
            if not healthy:
                return
            gateway_starts = 3 if self.secured else 1
            for g in range(gateway_starts):
                try:
                    self.wait_healthy(timeout=30 if self.secured and g + 1 < gateway_starts else 60)
                    if recorder:
                        self.wait_recorder(timeout=30 if self.secured and g + 1 < gateway_starts else 60)
                    # The gateway hears the estimator and the plant (their node status): a pair
                    # that never authenticated (the gateway and the estimator, in a loaded
                    # parallel run) left every estimates stream empty.
                    self.wait_nodes(("mrac-estimator", "mrac-plant"),
                                    timeout=30 if self.secured and g + 1 < gateway_starts else 60)
                    return
                except (AssertionError, RuntimeError) as e:
                    if g + 1 == gateway_starts:
                        if attempt == 1 or not self.secured:
                            raise
                        sys.stderr.write("[test] %s\n[test] starting the whole stack again\n" % str(e)[:600])
                        self._stack("down", timeout=120)
                        break
                    sys.stderr.write("[test] %s\n[test] starting the gateway again (%d of %d)\n"
                                     % (str(e)[:600], g + 1, gateway_starts - 1))
                    self.kill("gateway")
                    self.start_gateway(port=0)

    def wait_recorder(self, timeout=30):
        """Until the gateway mirrors a live recorder's status (a secured recorder's first
        status arrives once its DDS handshakes are done, seconds after it started)."""
        lab = self.lab("viewer")
        inactive = Lab.__init__.__globals__["pb"].NODE_STATE_INACTIVE

        last = []

        def live():
            last[:] = [lab.recorder_status()]
            return last[0].state == inactive
        wait_for("the gateway to mirror a live mrac-recorder (inactive, idle)", live, timeout,
                 seen=lambda: "%s\n%s" % (last[0] if last else "no status", self.log("recorder", tail=3000)))

    def wait_nodes(self, names, timeout=30):
        """Until the gateway mirrors a fresh status (less than 2 s old) of each node named."""
        lab = self.lab("viewer")
        wait_for("the gateway to hear %s" % ", ".join(names),
                 lambda: set(names) <= {n.node for n in lab.status().nodes if n.age_s < 2.0}, timeout,
                 seen=lambda: [(n.node, round(n.age_s, 1)) for n in lab.status().nodes])

    def wait_healthy(self, want="SERVING", timeout=30):
        lab = self.lab("viewer")

        last = []

        def healthy():
            last[:] = [lab.health()]
            return last[0] == want
        wait_for("the gateway's health %s" % want, healthy, timeout,
                 seen=lambda: "%s\n%s" % (last[0] if last else "no answer", self.log("gateway", tail=3000)))
        return time.monotonic()

    SIGNALS = {signal.SIGKILL: "KILL", signal.SIGTERM: "TERM", signal.SIGINT: "INT", signal.SIGSTOP: "STOP",
               signal.SIGCONT: "CONT", signal.SIGTSTP: "TSTP"}

    def kill(self, name, sig=signal.SIGKILL):
        """Signals service NAME (mrac stack kill); KILL, TERM and INT return once it is gone
        (reaped by the stack's keeper)."""
        r = self._stack("kill", name, "--signal", self.SIGNALS[sig], "--timeout", "30")
        if r.returncode != 0:
            raise RuntimeError("mrac stack kill %s failed (exit %d): %s" % (name, r.returncode, r.stderr.strip()))

    def log(self, name, tail=None):
        """The whole log of a service (checks search all of it: on a loaded machine a slow run
        fills the end with lease renewals); tail=N: its last N characters, for messages."""
        try:
            with open(os.path.join(self.stack_dir, "logs", name + ".log"), errors="replace") as f:
                text = f.read()
        except OSError:
            return ""
        return text[-tail:] if tail else text

    def mrac(self, *args, who="admin", timeout=900):
        """Runs `mrac lab ...` against this stack; returns the CompletedProcess. The timeout
        is the outer bound of a hung call, not of a run: a 3 s lockstep run (`run start
        --wait`) took over 120 s on two cores beside two busy loops and two compilers."""
        cmd = [os.path.join(BIN, "mrac"), "lab", "--server", self.server, "--ca", self.path("pki", "ca.pem"),
               "--token-file", self.path("tokens", who + ".token")] + list(args)
        return subprocess.run(cmd, env=self.env, capture_output=True, text=True, timeout=timeout)

    def close(self):
        """Stops the stack (mrac stack down: every service, nothing left) and removes its folder."""
        if os.path.exists(os.path.join(self.stack_dir, "keeper.pid")):
            r = self._stack("down", timeout=120)
            if r.returncode != 0:
                sys.stderr.write("[test] mrac stack down: exit %d\n%s\n" % (r.returncode, r.stderr))
        if os.environ.get("NANOMRAC_TEST_KEEP"):
            sys.stderr.write("[test] kept %s\n" % self.dir)
        else:
            shutil.rmtree(self.dir, ignore_errors=True)
        close_lease(self._lease)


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
