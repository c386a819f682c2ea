#!/usr/bin/python3
"""Does one acquisition's RMS position error scatter as `opmloc plan` says? (docs/plan.md,
"One acquisition")

    /usr/bin/python3 bench/plan_spread.py [--preset adult32] [--runs 20] [--target-um 260]
                                          [--opmloc build/opmloc] [--confidence P]

One nominal helmet with tolerances 3 %/3 %/2 deg/2 deg, one plan (--calibrate full);
then --runs truths (each its own flex and miscalibration draw, seed k) rendered with the
plan's program (shielded, low-pass 100-200 Hz, 1.2 ms delay, noise seed k), demodulated
and localized with --calibrate full. Prints each run's RMS position error
(bench/plan_check.py: rigid fit) and, over the runs, the fraction inside the plan's 90 %
interval (expected 0.9), the fraction under the target (expected: the plan's
position_target_probability) and the RMS over runs against the bound (expected ~1).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="adult32")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--target-um", type=float, default=260)
    ap.add_argument("--target-axis-deg", type=float, default=0.5)
    ap.add_argument("--confidence", type=float, default=0)
    ap.add_argument("--opmloc", default=os.path.join(HERE, "..", "build", "opmloc"))
    a = ap.parse_args()
    w = tempfile.mkdtemp(prefix="opmloc_spread_")
    p = lambda *x: os.path.join(w, *x)
    B = lambda *args: subprocess.run([a.opmloc, "--quiet", *args], check=True)
    tol = "gain=0.03,moment=0.03,axis_deg=2,coil_axis_deg=2"
    B("layout", "--preset", a.preset, "--output", p("nom.json"), "--truth", p("t0.json"), "--miscalibrate", tol)
    plan_args = ["plan", "--layout", p("nom.json"), "--output", p("plan.json"), "--calibrate", "full",
                 "--target-position-um", str(a.target_um), "--target-axis-deg", str(a.target_axis_deg)]
    if a.confidence:
        plan_args += ["--confidence", str(a.confidence)]
    B(*plan_args)
    plan = json.load(open(p("plan.json")))["plan"]
    lo, hi = plan["rms_position_interval_90"]
    print(f"plan: {plan['duration']:.3f} s, bound {plan['rms_position'] * 1e6:.1f} um, scale known "
          f"{plan['rms_position_scale_known'] * 1e6:.1f} um, 90 % of runs in {lo * 1e6:.1f}-{hi * 1e6:.1f} um, "
          f"P(under {a.target_um:g} um) = {plan['position_target_probability']:.2f}")
    errs = []
    for k in range(1, a.runs + 1):
        B("layout", "--preset", a.preset, "--output", p("n.json"), "--truth", p("t.json"), "--miscalibrate", tol,
          "--seed", str(100 + k))
        B("simulate", "--layout", p("t.json"), "--schedule", p("plan.json"), "--output", p("rec"), "--ambient",
          "shielded", "--bandwidth-hz", "100,200", "--delay-ms", "1.2", "--seed", str(k))
        B("demodulate", p("rec"), "--output", p("c.json"))
        B("localize", "--layout", p("nom.json"), "--couplings", p("c.json"), "--calibrate", "full", "--output",
          p("poses.json"))
        out = subprocess.run(["/usr/bin/python3", os.path.join(HERE, "plan_check.py"), p("t.json"), p("poses.json")],
                             check=True, capture_output=True, text=True).stdout
        kv = dict(x.split("=") for x in out.split())
        errs.append(float(kv["position_um"]) * 1e-6)
        print(f"run {k:3d}: {errs[-1] * 1e6:7.1f} um ({errs[-1] / plan['rms_position']:.2f} x bound), ok {kv['ok']}",
              flush=True)
        subprocess.run(["rm", "-rf", p("rec")], check=True)
    e = np.array(errs)
    print(f"inside the 90 % interval: {np.mean((e >= lo) & (e <= hi)):.2f} (expected 0.90)")
    print(f"under the target: {np.mean(e <= a.target_um * 1e-6):.2f} "
          f"(expected {plan['position_target_probability']:.2f})")
    print(f"RMS over runs / bound: {np.sqrt(np.mean(e ** 2)) / plan['rms_position']:.2f} (expected ~1)")


if __name__ == "__main__":
    sys.exit(main())
