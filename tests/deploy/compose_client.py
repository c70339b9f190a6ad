#!/usr/bin/python3
"""Deploy.Compose, the part on the host: drives the stack of deploy/docker-compose.yml
through its gateway (127.0.0.1, TLS, tokens) with the Python client, the way a remote lab
client does, and checks what the containers did.

1. A shortened payload-change run (1 s, payload at 0.5 s, lockstep through the plant
   container) equals `mrac sim --config` of the same file: RMSE, max error and the final
   estimate, bit for bit.
2. The run's recording is in the recorder's volume (read on the host from the volume's
   mount point), complete, and `mrac report` of it gives the loop's RMSE; the gateway
   lists the same file.
3. A realtime run (in-process twin of the loop container): the estimator container's
   process is killed (SIGKILL, as a crash); the loop runs on (its run time keeps going),
   declares the estimator lost, docker restarts the container, and the restarted
   estimator is bound to the run and its theta_c take effect for 2 s of the run, which the
   test then stops (a run until stopped: however long the restart takes on a loaded host).
4. The loop's log says what real time it was granted in the container.

Prints one line per measurement; exit 0 when all hold (unittest's verdict)."""
import json
import os
import subprocess
import sys
import time
import unittest

STATE = os.environ["NANOMRAC_COMPOSE_DIR"]
PROJECT = os.environ["COMPOSE_PROJECT_NAME"]
BIN = os.environ["NANOMRAC_BIN_DIR"]
DOCKER = os.environ.get("DOCKER", "docker")
RT_BUDGET = int(os.environ.get("NANOMRAC_LOOP_RT_RUNTIME_US", "0"))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "clients", "python"))
sys.path.insert(0, os.path.join(os.path.dirname(BIN), "python"))
os.environ.setdefault("NANOMRAC_PYTHON_STUBS", os.path.join(os.path.dirname(BIN), "python"))
from nanomrac_lab import Lab  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "support"))
from waiting import wait_for  # noqa: E402

# Virtual time, a plant that may stall for seconds on a loaded host (as tests/gateway/stack.py).
SHORT = """experiment: {name: payload-step, duration: 1, change_time: 0.5}
estimator: {map_every: 40, theta_delay: 400}
twin: {mode: twin, seed: 1}
loop: {clock: lockstep, daq: dds, daq_timeout_ms: 10000}
"""
# Realtime with the loop's in-process twin; the estimator is declared lost after 1 s
# without theta_c (the default is 3 s), so the restarted one takes over within the run
# (about 3 s of run time after the kill here, 4.4 s next to two busy loops, more beside the
# suite's other tests: the run goes on until the test has seen the takeover, and stops it).
REALTIME = """experiment: {name: payload-step, duration: 0, change_time: 6}
estimator: {map_every: 40, theta_delay: 400}
twin: {mode: twin, seed: 1}
loop: {clock: realtime, daq: twin, estimator_timeout_ms: 1000}
"""


def say(*a):
    print("[compose-test]", *a, flush=True)


def sh(*cmd, check=True, timeout=120):
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise AssertionError("%s: exit %d: %s" % (" ".join(cmd), r.returncode, r.stderr.strip()[-800:]))
    return r.stdout


STACK = os.path.join(STATE, "stack")  # the compose stack's folder for `mrac stack` (deploy/compose.sh up)


def stack(*args):
    """`mrac stack ARGS --dir STACK`: the one launcher's view of the compose stack."""
    return sh(os.path.join(BIN, "mrac"), "stack", *args, "--dir", STACK)


def service(name):
    """Service NAME of the compose stack as `mrac stack status` reports it (container, host
    pid, state, health, restarts)."""
    st = json.loads(subprocess.run([os.path.join(BIN, "mrac"), "stack", "status", "--dir", STACK],
                                   capture_output=True, text=True, timeout=60).stdout)
    return next(x for x in st["services"] if x["name"] == name)


def write(name, text):
    p = os.path.join(STATE, name)
    with open(p, "w") as f:
        f.write(text)
    return p


class Compose(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.lab = Lab(token_file=os.path.join(STATE, "tokens", "admin.token"))

    def test_1_payload_change_run_equals_mrac_sim_and_is_recorded(self):
        lab = self.lab
        cfg = write("short.yaml", SHORT)
        ref = json.loads(sh(os.path.join(BIN, "mrac"), "sim", "--config", cfg, "--json", "--no-progress", timeout=300))
        t0 = time.monotonic()
        with lab.lease(ttl_s=60):
            self.assertTrue(lab.apply(cfg).result.accepted)
            run = lab.start_run("payload-step", duration_s=1, change_time_s=0.5)
            # However slowly a loaded host runs it (0.02 of real time seen here, i.e. 50 s),
            # but not stuck: no progress for 60 s ends the wait, naming the run time reached.
            done = lab.wait(run, timeout=600, stall_s=60)
        wall = time.monotonic() - t0
        s, t, f = done.summary, ref["tracking"], ref["estimates"]["final"]
        say("lockstep 1 s run through the containers: %.1f s wall (real-time factor %.2f); RMSE %.17g um, "
            "mrac sim %.17g um" % (wall, 1.0 / wall, s.rmse_um, t["rmse_um"]))
        self.assertEqual(s.end, lab.pb.RUN_END_COMPLETED, s.reason)
        self.assertEqual(s.rmse_um, t["rmse_um"])
        self.assertEqual(s.max_err_um, t["max_err_um"])
        self.assertEqual((s.final_estimate.b0, s.final_estimate.a1, s.final_estimate.a0), (f["b0"], f["a1"], f["a0"]))
        self.assertEqual(s.samples, 40000)

        # The recording, in the volume (on the host, where docker keeps it) and listed by the gateway.
        run_id = done.name.split("/")[-1]
        mount = sh(DOCKER, "volume", "inspect", "-f", "{{.Mountpoint}}", PROJECT + "_recordings").strip()
        # The recorder closes a run's file `linger` (2 s) after the summary reaches it, or up to
        # 10 s later while sample blocks are still repaired; behind a loaded host's secured
        # containers that took up to 30 s here (the time is said).
        t_end = time.monotonic()
        listed = wait_for("the gateway to list a complete recording of run %s" % run_id,
                          lambda: [r for r in lab.recordings() if ("run-%s-" % run_id) in r.name and r.complete], 90,
                          seen=lambda: [(r.name, r.complete) for r in lab.recordings()])
        path = os.path.join(mount, listed[0].name.split("/", 1)[1])
        say("the run's recording listed complete %.1f s after the run's end" % (time.monotonic() - t_end))
        self.assertTrue(os.path.isfile(path), path)
        info = json.loads(sh(os.path.join(BIN, "mrac"), "record", "info", path, "--json"))
        rep = json.loads(sh(os.path.join(BIN, "mrac"), "report", path, "--json"))
        say("recording in volume %s_recordings: %s, %d bytes, %d messages" %
            (PROJECT, os.path.basename(path), os.path.getsize(path), info.get("messages", -1)))
        self.assertEqual(rep["summary"]["rmse_um"], s.rmse_um)
        blocks = [c for c in info["channels"] if c["topic"] == "nanomrac/samples"]
        self.assertEqual(blocks[0]["messages"], 200)  # 40 000 samples, 200 per block: all of them

    def test_2_a_killed_estimator_is_restarted_and_takes_over_while_the_loop_runs_on(self):
        lab = self.lab
        cfg = write("realtime.yaml", REALTIME)
        restarts0 = service("estimator")["restarts"]
        trace = []  # (wall s, run time s, estimator alive, theta sequence)
        killed_at = None
        with lab.lease(ttl_s=60):
            self.assertTrue(lab.apply(cfg).result.accepted)
            run = lab.start_run("payload-step", duration_s=0, change_time_s=6, clock="realtime")
            t0 = time.monotonic()
            back_at = None  # (run time, theta sequence) when the restarted estimator was first seen
            while time.monotonic() - t0 < 120:
                st = lab.status()
                now = time.monotonic() - t0
                if st.run != run.name:
                    time.sleep(0.05)  # the trace's sampling period
                    continue  # the status still shows the previous run
                trace.append((now, st.run_time_s, st.estimator_alive, st.counters.theta_sequence))
                if killed_at is None and st.run_active and st.run_time_s >= 1.0 and st.estimator_alive:
                    # A crash: SIGKILL to its process (until it is gone); docker's restart policy applies.
                    pid = stack("kill", "estimator", "--signal", "KILL").strip()
                    killed_at = now
                    say("killed the estimator (host pid %s) at run time %.2f s" % (pid, st.run_time_s))
                if st.run == run.name and not st.run_active:
                    break
                lost = killed_at is not None and any(not x[2] for x in trace if x[0] > killed_at)
                if lost and back_at is None and st.estimator_alive:
                    back_at = (st.run_time_s, st.counters.theta_sequence)
                # The takeover seen: the new estimator's theta_c have kept coming for 2 s of the run.
                if back_at and st.run_time_s >= back_at[0] + 2.0 and st.counters.theta_sequence > back_at[1]:
                    break
                time.sleep(0.1)  # the trace's sampling period (the experiment: status against time)
            lab.stop_run(run)
            done = lab.wait(run, timeout=60)
        s = done.summary
        self.assertIsNotNone(killed_at, "the run never had a live estimator to kill")
        # The status's run time is this run's from its start (never the previous run's).
        times = [x[1] for x in trace]
        self.assertEqual(times, sorted(times), "the status's run time went backwards: %s" % times[:20])
        after = [x for x in trace if x[0] > killed_at]
        first_lost = next((i for i, x in enumerate(after) if not x[2]), None)
        self.assertIsNotNone(first_lost, "the loop never reported the estimator lost")
        first_back = next((i for i in range(first_lost, len(after)) if after[i][2]), None)
        self.assertIsNotNone(first_back, "the restarted estimator never delivered theta_c")
        lost, back = after[first_lost:first_back], after[first_back:]
        # The loop ran on while no estimator was there: its run time kept growing.
        say("estimator lost from run time %.2f s to %.2f s (wall %.1f s after the kill), back at %.2f s; "
            "theta sequence %d when lost, %d at the end" % (lost[0][1], lost[-1][1], lost[0][0] - killed_at,
                                                           back[0][1], lost[0][3], back[-1][3]))
        self.assertGreater(back[0][1], lost[0][1])
        self.assertGreater(back[-1][3], back[0][3])  # the new estimator's theta_c keep coming
        self.assertEqual(s.end, lab.pb.RUN_END_STOPPED, s.reason)
        self.assertGreaterEqual(s.estimator_losses, 1)
        self.assertGreaterEqual(s.samples, round(back[-1][1] * 40000))  # every sample of the run, at 40 kHz
        restarts = service("estimator")["restarts"]
        self.assertGreater(restarts, restarts0)
        out = subprocess.run([DOCKER, "logs", service("loop")["container"]], capture_output=True, text=True, timeout=60)
        log = out.stdout + out.stderr
        bound = sorted({line.split("estimator ")[1].split(" ")[0] for line in log.splitlines()
                        if "run %s: theta_c from the estimator" % s_run(done) in line and "bound" in line})
        say("estimator restarts %d; estimators bound to the run: %s; summary: theta_c applied %d, losses %d, "
            "overruns %d" % (restarts - restarts0, ", ".join(bound), s.theta_applied, s.estimator_losses, s.overruns))
        self.assertGreaterEqual(len(bound), 2, log[-2000:])
        # Real time in the container: granted where dockerd gives the loop's cgroup an RT
        # budget; otherwise refused, and the loop says so and runs on (as it just did).
        refused = [line for line in log.splitlines() if "run %s: real time not fully granted" % s_run(done) in line]
        say("real time in the loop's container (RT budget %d us/s): %s" %
            (RT_BUDGET, "; ".join(x.split("granted: ", 1)[1] for x in refused) if refused else "SCHED_FIFO and mlockall granted"))
        if RT_BUDGET > 0:
            self.assertEqual(refused, [])
        else:
            self.assertTrue(any("FIFO" in x or "fifo" in x or "sched" in x.lower() for x in refused), log[-2000:])


def s_run(done):
    return done.name.split("/")[-1]


if __name__ == "__main__":
    unittest.main(verbosity=2)
