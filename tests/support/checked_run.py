#!/usr/bin/python3
"""Runs one test and checks that it left nothing behind (ctest runs every integration test
through it: tests/CMakeLists.txt).

    checked_run.py [--exclusive] CMD ARGS...

- The test gets a temporary folder of its own (TMPDIR and TEST_TMPDIR, which gtest's
  TempDir(), Python's tempfile and mktemp honour), removed when the test passes, kept and
  named when it fails.
- The test runs in a session of its own (autogroup scheduling: busy processes of other
  sessions share the CPU with it, as with a deployed stack) and dies with this wrapper.
- Every process the test starts inherits NANOMRAC_TEST_TAG; after the test, none may still
  run (15 s of grace for stops in progress): one that does is a leak — listed, killed, and
  the test fails.
- With --exclusive (tests that run alone, RUN_SERIAL: nothing else of the suite runs
  beside them), also: no network namespace, Docker container or dockerd that was not there
  before, and no new entry named *nanomrac* or *mrac* in /tmp outside the test's folder
  (the machine's DDS domain locks, /tmp/nanomrac-locks, are shared by design).

Exit: the test's own code (77 stays a skip), or 1 when it passed but leaked."""
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

LOCKS = os.environ.get("NANOMRAC_LOCK_DIR") or "/tmp/nanomrac-locks"


def tagged(tag):
    """Pids (and command lines) of live processes whose environment carries the tag."""
    found = {}
    needle = ("NANOMRAC_TEST_TAG=" + tag).encode()
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            with open("/proc/%s/environ" % pid, "rb") as f:
                if needle not in f.read().split(b"\0"):
                    continue
            with open("/proc/%s/stat" % pid) as f:
                if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                    continue  # a zombie holds nothing; its parent reaps it
            with open("/proc/%s/cmdline" % pid, "rb") as f:
                found[int(pid)] = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue  # gone meanwhile, or not ours to read
    return found


def netns():
    if not shutil.which("ip"):
        return set()
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return {line.split()[0] for line in out.splitlines() if line.strip()}


def containers():
    if not shutil.which("docker") or not os.path.exists("/var/run/docker.sock"):
        return set()
    out = subprocess.run(["docker", "ps", "-aq", "--no-trunc"], capture_output=True, text=True, timeout=60)
    return set(out.stdout.split())


def dockerd():
    return subprocess.run(["pgrep", "-x", "dockerd"], capture_output=True).returncode == 0


def tmp_entries(mine):
    keep = {os.path.realpath(mine), os.path.realpath(LOCKS)}
    # Another test's folder (a second ctest on the machine) is its own wrapper's to remove.
    return {e for e in os.listdir("/tmp")
            if ("nanomrac" in e or "mrac" in e) and not e.startswith("nanomrac-test.")
            and os.path.realpath(os.path.join("/tmp", e)) not in keep}


def die_with_parent():
    """In the child before exec: SIGKILL when this wrapper dies (prctl PR_SET_PDEATHSIG)."""
    import ctypes
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # 1: PR_SET_PDEATHSIG


def shm_segments():
    try:
        return {e for e in os.listdir("/dev/shm") if "fastrtps_" in e or "fastdds_" in e}
    except OSError:
        return set()


def main(argv):
    exclusive = argv[:1] == ["--exclusive"]
    cmd = argv[1:] if exclusive else argv
    if not cmd:
        print(__doc__, file=sys.stderr)
        return 2
    folder = tempfile.mkdtemp(prefix="nanomrac-test.")
    tag = os.path.basename(folder)
    before = (netns(), containers(), dockerd(), tmp_entries(folder), shm_segments()) if exclusive else None
    env = dict(os.environ, TMPDIR=folder, TEST_TMPDIR=folder, NANOMRAC_TEST_TAG=tag)
    # A session of its own (as the services it starts get, and as `mrac stack` gives a
    # stack): with the kernel's autogroup scheduling, CPU is shared between sessions first,
    # so busy processes elsewhere on the machine slow the test as much as they slow a
    # deployed stack, not as if they ran inside it. Killed with this wrapper.
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, preexec_fn=die_with_parent)
    try:
        rc = proc.wait()
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        rc = proc.wait()
    problems = []
    end = time.monotonic() + 15
    left = tagged(tag)
    while left and time.monotonic() < end:
        time.sleep(0.2)
        left = tagged(tag)
    for pid, line in sorted(left.items()):
        problems.append("process %d still runs: %s" % (pid, line))
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    if exclusive:
        ns0, c0, d0, t0, s0 = before
        for n in sorted(netns() - ns0):  # named, not deleted: it may not be this test's
            problems.append("network namespace %s left" % n)
        for c in sorted(containers() - c0):
            problems.append("Docker container %s left" % c[:12])
        if dockerd() and not d0:
            problems.append("a dockerd runs that did not before")
        for e in sorted(tmp_entries(folder) - t0):
            problems.append("/tmp/%s left outside the test's folder" % e)
        for e in sorted(shm_segments() - s0):
            problems.append("/dev/shm/%s left (a Fast DDS shared-memory segment)" % e)
    if problems:
        print("[checked_run] the test left behind:\n  " + "\n  ".join(problems), file=sys.stderr)
    if rc == 0 and problems:
        rc = 1
    if rc == 0 or rc == 77:
        shutil.rmtree(folder, ignore_errors=True)
    else:
        print("[checked_run] the test's folder is kept: %s" % folder, file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
