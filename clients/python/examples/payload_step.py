#!/usr/bin/python3
"""The paper's payload-change experiment (Fig. 10), run remotely through mrac-gateway.

    . out/lab/env                      # deploy/lab.sh up wrote it
    /usr/bin/python3 clients/python/examples/payload_step.py --out out/lab/fig10.png

Applies the configuration (admin token; --no-apply to keep the one in force), holds the
operator lease, starts the run, streams the estimates while it runs, and plots b0, a1, a0
against time with the Table I values of the stage without and with the payload. Exit 0 when
the run completed; 3 when it ended otherwise (fault, stopped, lost: its reason on stderr, the
figure still written).
"""
import argparse
import os
import sys
import threading

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from nanomrac_lab import Lab  # noqa: E402

TABLE1 = {"without payload": (2.33e6, 131.0, 21.9e6), "with payload": (1.97e6, 127.0, 18.1e6)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=os.path.join(os.path.dirname(__file__), "..", "..", "..", "deploy", "configs",
                                                     "payload_step.yaml"))
    ap.add_argument("--no-apply", action="store_true", help="keep the configuration in force")
    ap.add_argument("--duration", type=float, default=10.0, help="s (paper: 10)")
    ap.add_argument("--change-time", type=float, default=5.0, help="s: payload added (paper: 5)")
    ap.add_argument("--out", default="fig10.png")
    a = ap.parse_args()

    lab = Lab()
    with lab.lease(ttl_s=30):
        if not a.no_apply:
            cfg = lab.apply(a.config)
            print("applied configuration %d" % cfg.applied.config_id)
        got = {}
        t = threading.Thread(target=lambda: got.update(lab.estimates()))  # the next run's estimates
        t.start()
        run = lab.start_run("payload-step", duration_s=a.duration, change_time_s=a.change_time)
        print("started %s" % run.name)
        show = (lambda s: print("\r  t = %5.2f s, rmse (1 s) %.4f um" % (s.run_time_s, s.rmse_um), end="",
                                flush=True)) if sys.stdout.isatty() else None
        done = lab.wait(run, progress=show)
        t.join()
    s = done.summary
    print("%s%s: %s; RMSE over the %s %.4f um (%.2f %%), max %.4f um" % ("\n" if sys.stdout.isatty() else "", done.name, pb_end(lab, s.end), s.window,
                                                                        s.rmse_um, 100 * s.rmse_rel, s.max_err_um))
    completed = s.end == lab.pb.RUN_END_COMPLETED
    if not completed:
        print("the run did not complete: %s (the figure shows what it had)" % s.reason, file=sys.stderr)
    print("final estimate b0 %.6g, a1 %.6g, a0 %.6g" % (got["b0"][-1], got["a1"][-1], got["a0"][-1]))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tt = got["k"] / done.fs  # the run's own sampling rate (its configuration's design.fs)
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for i, (name, unit) in enumerate((("b0", "um/(s^2 V)"), ("a1", "1/s"), ("a0", "1/s^2"))):
        ax[i].plot(tt, got[name], lw=1.2, label="estimate")
        for j, (case, vals) in enumerate(TABLE1.items()):
            ax[i].axhline(vals[i], ls="--", lw=0.8, color="C%d" % (j + 1), label="Table I " + case)
        ax[i].axvline(a.change_time, color="k", lw=0.6)
        ax[i].set_ylabel("%s (%s)" % (name, unit))
        ax[i].grid(True)
    ax[0].legend(loc="best", fontsize=8)
    ax[0].set_title("Fig. 10 remotely: estimates, payload added at %.1f s (%s)" % (a.change_time, done.name), fontsize=10)
    ax[2].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print("wrote %s" % a.out)
    return 0 if completed else 3  # a run that did not complete is not the experiment


def pb_end(lab, e):
    return lab.pb.RunEnd.Name(e).replace("RUN_END_", "").lower()


if __name__ == "__main__":
    sys.exit(main())
