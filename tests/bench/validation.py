#!/usr/bin/env python3
"""Runs the experiments of docs/validation.md with the real `mrac sim` and prints the
tables as markdown. Numbers, not a test. Usage: tests/bench/validation.py [build/bin/mrac]"""
import json
import subprocess
import sys

MRAC = sys.argv[1] if len(sys.argv) > 1 else "build/bin/mrac"
PAPER = {  # Table III: b0, a1, a0, b0/a0, RMSE um, RMSE rel, max um, max rel
    "stationary-1": (2.79e6, 297, 21.4e6, 0.130, 0.113, 0.0652, 0.213, 0.0731),
    "stationary-2": (2.33e6, 32.9, 17.8e6, 0.131, 0.101, 0.0582, 0.186, 0.0640),
    "stationary-3": (2.46e6, -95.0, 17.1e6, 0.144, 0.282, 0.0815, 0.520, 0.0894),
}


def sim(*args):
    cmd = [MRAC, "sim", "--no-progress", "--json", *args]
    p = subprocess.run(cmd, capture_output=True, text=True)
    j = json.loads(p.stdout) if p.stdout.strip() else {}
    j["_cmd"] = "mrac sim " + " ".join(args)
    j["_code"] = p.returncode
    j["_err"] = p.stderr.strip()
    return j


def pct(x):
    return "%.2f %%" % (100 * x)


def fmt_t(v):
    return "never" if v is None else "%.3f" % v


def section1():
    print("### 1. Ideal plant, initial estimates at 70 %\n")
    print("| variant | within 5 % after start (b0, a1, a0) s | after the change (b0, a1, a0) s | final relative error (b0, a1, a0) | RMSE rel | command |")
    print("|---|---|---|---|---|---|")
    for name, extra in [("paper's law (kappa 2)", []), ("kappa 3", ["--kappa", "3"]),
                        ("least squares", ["--law", "least-squares"]), ("paper's law, map every sample", ["--map-every", "1"])]:
        j = sim("--experiment", "payload-step", "--plant", "ideal", "--initial-estimate-scale", "0.7", *extra)
        c, a, f, t = j["convergence_s"], j["convergence_after_change_s"], j["estimates"]["final"], j["truth"]["after"]
        print("| %s | %s | %s | %.1e, %.1e, %.1e | %s | `%s` |" % (
            name, ", ".join(fmt_t(c[k]) for k in ("b0", "a1", "a0")), ", ".join(fmt_t(a[k]) for k in ("b0", "a1", "a0")),
            f["b0"] / t["b0"] - 1, f["a1"] / t["a1"] - 1, f["a0"] / t["a0"] - 1, pct(j["tracking"]["rmse_rel"]), j["_cmd"]))
    print()


def table3_rows(label, extra, show_paper):
    for case in ("stationary-1", "stationary-2", "stationary-3"):
        j = sim("--experiment", case, *extra)
        if j.get("diverged") or j["_code"] != 0:
            print("| %s | %s | diverged: %s | | | | | | `%s` |" % (label, case, j.get("what", j["_err"]), j["_cmd"]))
            continue
        e, t, tr = j["estimates"]["mean_last_second"], j["truth"]["before"], j["tracking"]
        gain_err = e["dc_gain_um_per_v"] / t["dc_gain_um_per_v"] - 1
        print("| %s | %s | %.3g, %.0f, %.3g | %.4f (truth %.4f, %+.1f %%) | %.3f um, %s | %.3f um, %s | `%s` |" % (
            label, case, e["b0"], e["a1"], e["a0"], e["dc_gain_um_per_v"], t["dc_gain_um_per_v"], 100 * gain_err,
            tr["rmse_um"], pct(tr["rmse_rel"]), tr["max_err_um"], pct(tr["max_err_rel"]), j["_cmd"]))
        if show_paper:
            p = PAPER[case]
            print("| paper (Table III) | %s | %.3g, %.0f, %.3g | %.3f | %.3f um, %s | %.3f um, %s | |" % (
                case, p[0], p[1], p[2], p[3], p[4], pct(p[5]), p[6], pct(p[7])))


def header():
    print("| scheme | case | estimates b0, a1, a0 (last 1 s) | b0/a0 um/V | RMSE | max error | command |")
    print("|---|---|---|---|---|---|---|")


def section2():
    print("### 2. The paper's scheme on the twin (Table III)\n")
    header()
    table3_rows("nanomrac, paper's scheme", [], True)
    print()
    j = sim("--experiment", "payload-step")
    c, a = j["convergence_s"], j["convergence_after_change_s"]
    print("Payload change (Fig. 10), `%s`: truth before b0 = %.3g, after %.3g; final estimates %.3g, %.0f, %.3g; "
          "within 5 %% after the change: b0 %s s, a1 %s, a0 %s s; RMSE over the last second %s.\n" % (
              j["_cmd"], j["truth"]["before"]["b0"], j["truth"]["after"]["b0"], j["estimates"]["final"]["b0"],
              j["estimates"]["final"]["a1"], j["estimates"]["final"]["a0"], fmt_t(a["b0"]), fmt_t(a["a1"]),
              fmt_t(a["a0"]), pct(j["tracking"]["rmse_rel"])))


def section3():
    print("### 3. Without the pre-filter\n")
    print("| plant | pre-filter | Gamma | outcome | command |")
    print("|---|---|---|---|---|")
    for plant, pf, g in [("twin", "paper", "5e6,5e1,5e7"), ("twin", "none", "5e6,5e1,5e7"), ("twin", "none", "5e5,5,5e6"),
                         ("twin", "none", "5e4,5e-1,5e5"), ("twin", "none", "5e3,5e-2,5e4"), ("twin", "none", "5e2,5e-3,5e3"),
                         ("twin", "none", "5e1,5e-4,5e2"), ("ideal", "none", "5e6,5e1,5e7"), ("ideal", "none", "5e3,5e-2,5e4")]:
        j = sim("--experiment", "stationary-1", "--plant", plant, "--prefilter", pf, "--gamma", g)
        if j.get("diverged"):
            out = "diverged at %.3f s: %s" % (j["at_s"], j["what"].split(":")[0])
        else:
            e = j["estimates"]["mean_last_second"]
            out = "RMSE %s, b0/a0 %.4f, a1 %.0f" % (pct(j["tracking"]["rmse_rel"]), e["dc_gain_um_per_v"], e["a1"])
        print("| %s | %s | %s | %s | `%s` |" % (plant, pf, g, out, j["_cmd"]))
    print()


def section4():
    print("### 4. nanomrac's variants on the same twin\n")
    header()
    for label, extra in [("projection", ["--projection"]),
                         ("projection, W1 400-900 Hz", ["--projection", "--w1", "400:900"]),
                         ("least squares + projection", ["--law", "least-squares", "--projection"]),
                         ("a1 fixed (Gamma_a1 ~ 0), W1 400-900 Hz", ["--gamma", "5e6,1e-9,5e7", "--w1", "400:900"])]:
        table3_rows(label, extra, False)
    for label, extra in [("harmonic feedforward (8 odd harmonics)", ["--harmonics", "8"]),
                         ("harmonic feedforward + projection, W1 400-900 Hz", ["--harmonics", "8", "--projection", "--w1", "400:900"])]:
        table3_rows(label, extra, False)
    j = sim("--experiment", "payload-step", "--harmonics", "8")
    print()
    print("Payload change with harmonic feedforward, `%s`: RMSE over the last second %s, max %s.\n" % (
        j["_cmd"], pct(j["tracking"]["rmse_rel"]), pct(j["tracking"]["max_err_rel"])))
    print("Floor of the linear MRC on this twin: theta_hat frozen at the twin's effective values\n")
    print("| case | fixed theta_hat | RMSE | command |")
    print("|---|---|---|---|")
    for case, th in [("stationary-1", "2.818e6,131,2.19e7"), ("stationary-1", "2.818e6,500,2.19e7"),
                     ("stationary-2", "2.37e6,127,1.81e7"), ("stationary-3", "2.689e6,127,1.81e7")]:
        j = sim("--experiment", case, "--initial-estimate", th, "--gamma", "1e-9,1e-9,1e-9", "--duration", "3")
        print("| %s | %s | %s | `%s` |" % (case, th, pct(j["tracking"]["rmse_rel"]), j["_cmd"]))
    print()


if __name__ == "__main__":
    section1()
    section2()
    section3()
    section4()
