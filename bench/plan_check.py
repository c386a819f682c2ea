#!/usr/bin/python3
"""Achieved against predicted accuracy of a localization (used by bench/plan_bench.sh).

usage: plan_check.py TRUE_LAYOUT POSES [SCHEDULE]

Positions: the estimate fitted rigidly (Kabsch) onto the true positions, RMS of what is
left (a frame is a convention; the fit removes only the 6 rigid dof). Sensing axes: the
estimate's calibrated axes turned by the same rotation, angle to the true axes (the true
sensor rotation times its true measure axes). Prints one line of key=value pairs; with a
schedule from `opmloc plan`, also the prediction and the ratios."""
import json
import sys

import numpy as np


def load(p):
    with open(p) as f:
        return json.load(f)


def kabsch(a, b):
    ca, cb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def main(argv):
    truth, poses = load(argv[1]), load(argv[2])
    default = truth["sensor_model"]
    true = {s["id"]: s for s in truth["sensors"]}
    est = [s for s in poses["sensors"] if s["id"] in true]
    ok = sum(s["status"] == "ok" for s in est)
    est = [s for s in est if "position" in s]  # a sensor not placed has no error to measure
    P = np.array([s["position"] for s in est], float)
    T = np.array([true[s["id"]]["position"] for s in est], float)
    G, t = kabsch(P, T)
    pos = np.sqrt(np.mean(np.sum((P @ G.T + t - T) ** 2, axis=1)))
    ang = []
    for s in est:
        if "calibration" not in s:
            continue
        ts = true[s["id"]]
        R = np.array(ts["axes"], float).T
        axes = np.array(ts.get("model", default)["measure_axes"], float)
        for a_est, a_true in zip(np.array(s["calibration"]["sensing_axes"], float), (R @ axes.T).T):
            u, v = G @ a_est, a_true / np.linalg.norm(a_true)
            ang.append(np.arccos(np.clip(np.dot(u, v) / np.linalg.norm(u), -1, 1)))
    axis = np.sqrt(np.mean(np.square(ang))) if ang else float("nan")
    out = {"sensors": len(poses["sensors"]), "ok": ok, "position_um": pos * 1e6, "axis_deg": np.degrees(axis),
           "diagnostics": len(poses.get("diagnostics", []))}
    if len(argv) > 3:
        plan = load(argv[3]).get("plan", {})
        if plan:
            out.update({"predicted_position_um": plan["rms_position"] * 1e6,
                        "predicted_axis_deg": np.degrees(plan["rms_sensing_axis"]),
                        "position_ratio": pos / plan["rms_position"],
                        "axis_ratio": axis / plan["rms_sensing_axis"], "duration_s": plan["duration"]})
    print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in out.items()))


if __name__ == "__main__":
    main(sys.argv)
