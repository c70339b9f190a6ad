#!/usr/bin/python3
"""Runs one test and checks that it left nothing behind (ctest runs every integration test
through it: tests/CMakeLists.txt). The suite runs in parallel (ctest -j), so each check is
of what the test can be held to alone:

    checked_run.py [--netns] [--docker] CMD ARGS...
    checked_run.py --snapshot FILE      (the fixture Suite.Snapshot: the machine before)
    checked_run.py --compare FILE       (the fixture Suite.LeftNothing: the machine after)

- The test gets a temporary folder of its own (TMPDIR and TEST_TMPDIR, which gtest's
  TempDir(), Python's tempfile and mktemp honour), removed when the test passes, kept and
  named when it fails.
- The test runs in a session of its own (autogroup scheduling: busy processes of other
  sessions share the CPU with it, as with a deployed stack) and dies with this wrapper.
- Every process the test starts inherits NANOMRAC_TEST_TAG; after the test, none may still
  run (15 s of grace for stops in progress): one that does is a leak — listed, killed, and
  the test fails.
- No new entry named *nanomrac* or *mrac* in /tmp outside the tests' folders may remain
  (the machine's DDS domain locks, /tmp/nanomrac-locks, are shared by design). In a
  parallel run an entry that goes within 2 s was a neighbour's temporary file; one that stays
  is named (it may be a neighbour's: a leak either way).
- --netns (the namespace tests, which name their namespaces nm<the tag's suffix>...): none
  of those left. --docker (the compose test, which runs alone): no Docker container or dockerd
  that was not there before.
- The suite's fixture compares the whole machine after every test with before it: network
  namespaces, containers, a dockerd, /tmp entries and Fast DDS shared-memory segments; and
  kills any test's process still running (after: a leak; before: an interrupted suite's).
- Every test prints its wall time and the CPU time of it and of the processes it waited
  for (`[checked_run] wall 12.3 s, cpu 4.5 s`), from which the suite's budget is read.

Exit: the test's own code (77 stays a skip), or 1 when it passed but leaked."""
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

LOCKS = os.environ.get("NANOMRAC_LOCK_DIR") or "/tmp/nanomrac-locks"


WRAPPER_PID = ".checked_run.pid"  # in the test's folder: this wrapper's pid, while it runs


def orphans():
    """Pids (and command lines) of processes of a test whose wrapper no longer runs (its
    folder's WRAPPER_PID names no live process): a suite interrupted, a wrapper killed. Those
    of another suite running on the machine at the same time are not orphans."""
    out = {}
    for pid, line in tagged(None).items():
        try:
            with open("/proc/%d/environ" % pid, "rb") as f:
                tag = next(e for e in f.read().split(b"\0") if e.startswith(b"NANOMRAC_TEST_TAG=")).decode()[18:]
            with open(os.path.join(tempfile.gettempdir(), tag, WRAPPER_PID)) as f:
                os.kill(int(f.read()), 0)
            continue  # its wrapper runs: not ours to judge
        except (OSError, ValueError, StopIteration):
            out[pid] = line
    return out


def tagged(tag):
    """Pids (and command lines) of live processes whose environment carries the tag (any
    test's tag for tag=None)."""
    found = {}
    needle = ("NANOMRAC_TEST_TAG=" + (tag or "nanomrac-test.")).encode()
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            with open("/proc/%s/environ" % pid, "rb") as f:
                env = f.read().split(b"\0")
                if not any(e == needle if tag else e.startswith(needle) for e in env):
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
    keep = {os.path.realpath(LOCKS)} | ({os.path.realpath(mine)} if mine else set())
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


ALL = {"netns", "docker", "tmp", "shm"}


def machine(folder=None, kinds=ALL):
    """What a test could leave on the machine, of the kinds named, as lists of names (JSON)."""
    m = {"netns": [], "containers": [], "dockerd": False, "tmp": [], "shm": []}
    if "netns" in kinds:
        m["netns"] = sorted(netns())
    if "docker" in kinds:
        m["containers"], m["dockerd"] = sorted(containers()), dockerd()
    if "tmp" in kinds:
        m["tmp"] = sorted(tmp_entries(folder))
    if "shm" in kinds:
        m["shm"] = sorted(shm_segments())
    return m


def left(before, after, kinds, tag=None):
    """The problems: what is in `after` and not in `before`, for the kinds named (namespaces:
    with `tag`, only those named for it, nm<tag's suffix>...: tests/deploy/netns_lib.sh)."""
    out = []
    if "netns" in kinds:  # named, not deleted: it may not be this test's
        mine = "nm" + tag.split(".", 1)[-1] if tag else ""
        out += ["network namespace %s left" % n for n in sorted(set(after["netns"]) - set(before["netns"]))
                if n.startswith(mine)]
    if "docker" in kinds:
        out += ["Docker container %s left" % c[:12] for c in sorted(set(after["containers"]) - set(before["containers"]))]
        if after["dockerd"] and not before["dockerd"]:
            out.append("a dockerd runs that did not before")
    if "tmp" in kinds:
        out += ["/tmp/%s left outside the tests' folders" % e for e in sorted(set(after["tmp"]) - set(before["tmp"]))]
    if "shm" in kinds:
        out += ["/dev/shm/%s left (a Fast DDS shared-memory segment)" % e
                for e in sorted(set(after["shm"]) - set(before["shm"]))]
    return out


def suite(mode, path):
    """The suite's fixture: --snapshot writes the machine's state, --compare checks against it."""
    import json
    # A test's process that outlived its test (and its wrapper: a suite interrupted, a wrapper
    # killed by ctest's timeout) is killed and named: before the suite (what an earlier,
    # interrupted suite left) and after it (a leak of this one).
    left_over = orphans()
    for pid in left_over:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    said = ["process %d of a test still runs (killed): %s" % (pid, line) for pid, line in sorted(left_over.items())]
    if mode == "--snapshot":
        if said:
            print("[checked_run] left by an earlier, interrupted run:\n  " + "\n  ".join(said), file=sys.stderr)
        with open(path, "w") as f:
            json.dump(machine(), f)
        print("[checked_run] the machine before the suite: %s" % path)
        return 0
    try:
        with open(path) as f:
            before = json.load(f)
    except OSError as e:
        print("[checked_run] no snapshot of the machine before the suite (%s): run Suite.Snapshot" % e, file=sys.stderr)
        return 1
    problems = said + left(before, machine(), ALL)
    if problems:
        print("[checked_run] the suite left behind:\n  " + "\n  ".join(problems), file=sys.stderr)
        return 1
    print("[checked_run] the suite left no test's process, network namespace, container, dockerd, /tmp entry or "
          "shared-memory segment")
    return 0


def main(argv):
    if argv[:1] in (["--snapshot"], ["--compare"]) and len(argv) == 2:
        return suite(argv[0], argv[1])
    kinds = {"tmp"}
    while argv and argv[0] in ("--netns", "--docker"):
        kinds.add(argv.pop(0)[2:])
    cmd = argv
    if not cmd or cmd[0].startswith("--"):
        print(__doc__, file=sys.stderr)
        return 2
    folder = tempfile.mkdtemp(prefix="nanomrac-test.")
    tag = os.path.basename(folder)
    with open(os.path.join(folder, WRAPPER_PID), "w") as f:
        f.write(str(os.getpid()))
    before = machine(folder, kinds)
    env = dict(os.environ, TMPDIR=folder, TEST_TMPDIR=folder, NANOMRAC_TEST_TAG=tag)
    # A session of its own (as the services it starts get, and as `mrac stack` gives a
    # stack): with the kernel's autogroup scheduling, CPU is shared between sessions first,
    # so busy processes elsewhere on the machine slow the test as much as they slow a
    # deployed stack, not as if they ran inside it. Killed with this wrapper.
    start = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, preexec_fn=die_with_parent)
    try:
        _, status, usage = os.wait4(proc.pid, 0)
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = rc = os.waitstatus_to_exitcode(status)
    # What the test cost: its wall time and the CPU of it and of the processes it waited for
    # (the suite's budget is read from these lines: docs/benchmarks.md).
    print("[checked_run] wall %.1f s, cpu %.1f s" % (time.monotonic() - start, usage.ru_utime + usage.ru_stime),
          file=sys.stderr)
    problems = []
    end = time.monotonic() + 15
    still = tagged(tag)
    while still and time.monotonic() < end:
        time.sleep(0.2)  # a poll: the processes' stops in progress, 15 s the bound
        still = tagged(tag)
    for pid, line in sorted(still.items()):
        problems.append("process %d still runs: %s" % (pid, line))
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    after = machine(folder, kinds)
    # An entry in /tmp that goes within 2 s was a neighbour's temporary file (the suite runs in
    # parallel), not a leak: only what stays is reported.
    end = time.monotonic() + 2
    while set(after["tmp"]) - set(before["tmp"]) and time.monotonic() < end:
        time.sleep(0.1)  # a poll: a neighbour's file being removed, 2 s the bound
        after["tmp"] = sorted(tmp_entries(folder))
    problems += left(before, after, kinds, tag)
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
