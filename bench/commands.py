#!/usr/bin/python3
"""Whole commands as users time them (issue 25): wall clock and x real time of
`demodulate` (128 sensors, 12.8 s: a recording directory and the same recording as a FIF
file with --layout/--schedule/--trigger), `clean` of that FIF (issue 24), `track` (128
sensors, 3 external coil sets, 10 s of nodding) and `localize` with --calibrate none and
full (a 128-sensor helmet miscalibrated 3 %/3 %/2 deg/2 deg, low-pass 100-200 Hz, 1.2 ms
delay: docs/performance.md), for one or two binaries run side by side (before/after in
one run).

    /usr/bin/python3 bench/commands.py [--before OLD_OPMLOC] [--after build/opmloc]
                                       [--repeat 3] [--workdir DIR]

Inputs are built once with the --after binary (layout, simulate; the FIF with MNE when
it is installed). Each figure is the median of --repeat runs; the couplings of the two
binaries are compared (max abs difference) as the accuracy check, and the localizations
by their RMS position error against the truth (bench/plan_check.py: rigid fit). Needs numpy; the FIF
case needs mne (skipped without it).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np


def run(binary, *args, env=None):
    t0 = time.perf_counter()
    subprocess.run([binary, "--quiet", *args], check=True, env=env)
    return time.perf_counter() - t0


def make_fif(rec, layout_in, layout_out, fif):
    import mne
    mne.set_log_level("ERROR")
    layout = json.load(open(layout_in))
    names = [f"{s['id']}-{a}" for s in layout["sensors"] for a in "XYZ"]
    for s in layout["sensors"]:
        s["channels"] = [f"{s['id']}-{a}" for a in "XYZ"]
    json.dump(layout, open(layout_out, "w"))
    x = np.load(os.path.join(rec, "samples.npy"))
    meta = json.load(open(os.path.join(rec, "recording.json")))
    x = np.nan_to_num(x, nan=6e-9)  # a blind emitter sits at the rail
    x = np.vstack([x[:1], x])
    stim = np.ones((x.shape[0], 1)) * 5.0
    stim[0] = 0.0
    info = mne.create_info(names + ["STI101"], meta["sample_rate"], ["mag"] * len(names) + ["stim"])
    raw = mne.io.RawArray(np.hstack([x, stim]).T, info, first_samp=1234)
    raw.set_meas_date(1.7e9)
    raw.save(fif, fmt="single", overwrite=True)


def max_diff(a, b):
    ma, mb = json.load(open(a))["measurements"], json.load(open(b))["measurements"]
    if len(ma) != len(mb):
        return float("inf")
    d = 0.0
    for x, y in zip(ma, mb):
        for k in ("coupling", "quadrature", "sigma"):
            if k in x:
                d = max(d, float(np.abs(np.array(x[k]) - np.array(y[k])).max()))
    return d


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", default=None)
    ap.add_argument("--after", default="build/opmloc")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--workdir", default=None)
    ap.add_argument("--only", default=None, help="run only the commands whose name contains this (e.g. localize)")
    a = ap.parse_args()
    want = lambda name: not a.only or a.only in name
    w = a.workdir or tempfile.mkdtemp(prefix="opmloc_commands_")
    os.makedirs(w, exist_ok=True)
    p = lambda *x: os.path.join(w, *x)
    new = a.after
    need_rec = want("demodulate") or want("track") or want("clean")
    if need_rec and not os.path.exists(p("rec", "samples.npy")):
        run(new, "layout", "--preset", "adult128", "--output", p("N.json"), "--truth", p("T.json"), "--seed", "3")
        run(new, "simulate", "--layout", p("T.json"), "--protocol", "fdm", "--duration-per-source", "0.1",
            "--output", p("rec"))
        run(new, "layout", "--preset", "adult128", "--external-sources", "3", "--output", p("TN.json"),
            "--truth", p("TT.json"), "--seed", "4")
        run(new, "simulate", "--layout", p("TT.json"), "--motion", "nod", "--output", p("trec"))
    if want("localize") and not os.path.exists(p("LC.json")):
        run(new, "layout", "--preset", "adult128", "--output", p("LN.json"), "--truth", p("LT.json"),
            "--miscalibrate", "gain=0.03,moment=0.03,axis_deg=2,coil_axis_deg=2")
        run(new, "simulate", "--layout", p("LT.json"), "--output", p("lrec"), "--bandwidth-hz", "100,200",
            "--delay-ms", "1.2", "--ambient", "shielded")
        run(new, "demodulate", p("lrec"), "--output", p("LC.json"))
    have_fif = os.path.exists(p("rec_raw.fif"))
    if not have_fif and (want("demodulate fif") or want("clean fif")):
        try:
            make_fif(p("rec"), p("N.json"), p("Nch.json"), p("rec_raw.fif"))
            have_fif = True
        except ImportError:
            print("mne not installed: the FIF case is skipped", file=sys.stderr)
    duration = json.load(open(p("rec", "recording.json")))["samples"] / 2000.0 if need_rec else 0
    tduration = json.load(open(p("trec", "recording.json")))["samples"] / 2000.0 if need_rec else 0
    cases = [("demodulate dir", duration, lambda b, tag: ["demodulate", p("rec"), "--output", p(f"C_dir_{tag}.json")])]
    if have_fif:
        cases.append(("demodulate fif", duration, lambda b, tag: [
            "demodulate", p("rec_raw.fif"), "--layout", p("Nch.json"), "--schedule", p("rec", "schedule.json"),
            "--trigger", "STI101", "--output", p(f"C_fif_{tag}.json")]))
        cases.append(("clean fif", duration, lambda b, tag: [
            "clean", p("rec_raw.fif"), "--layout", p("Nch.json"), "--schedule", p("rec", "schedule.json"),
            "--trigger", "STI101", "--output", p(f"clean_{tag}_raw.fif")]))
    cases.append(("track nod 3 sets", tduration, lambda b, tag: [
        "track", "--layout", p("TN.json"), "--recording", p("trec"), "--output", p(f"track_{tag}.tsv")]))
    for cal in ("none", "full"):
        cases.append((f"localize {cal}", None, lambda b, tag, cal=cal: [
            "localize", "--layout", p("LN.json"), "--couplings", p("LC.json"), "--calibrate", cal,
            "--output", p(f"P_{cal}_{tag}.json")]))
    cases = [c for c in cases if want(c[0])]
    bins = [("before", a.before)] if a.before else []
    bins.append(("after", new))
    print(f"{'command':<20} {'binary':<7} {'wall s (median)':>16} {'x real time':>12}")
    results = {}
    for name, dur, args in cases:
        for tag, b in bins:
            times = []
            for _ in range(a.repeat):  # interleaved with the other binary's runs below
                times.append(run(b, *args(b, tag)))
            results[(name, tag)] = statistics.median(times)
            rt = f"{dur / results[(name, tag)]:>12.1f}" if dur else f"{'-':>12}"
            print(f"{name:<20} {tag:<7} {results[(name, tag)]:>16.3f} {rt}")
        if a.before:
            print(f"{name:<20} ratio   {results[(name, 'before')] / results[(name, 'after')]:>16.2f} x faster")
    if a.before and need_rec:
        for kind in ("dir", "fif") if have_fif else ("dir",):
            if want(f"demodulate {kind}"):
                print(f"couplings {kind}: max abs difference before/after {max_diff(p(f'C_{kind}_before.json'), p(f'C_{kind}_after.json')):.3g} T")
        if want("track"):
            same = open(p("track_before.tsv")).read() == open(p("track_after.tsv")).read()
            print(f"track: output identical before/after: {same}")
        if want("clean fif"):
            import mne
            x = [mne.io.read_raw_fif(p(f"clean_{t}_raw.fif"), verbose="error").get_data() for t in ("before", "after")]
            print(f"clean fif: max abs difference before/after {np.abs(x[0] - x[1]).max():.3g} T")
    check = os.path.join(os.path.dirname(os.path.abspath(__file__)), "plan_check.py")
    for cal in ("none", "full") if want("localize") else ():
        for tag, _ in bins:
            r = subprocess.run([sys.executable, check, p("LT.json"), p(f"P_{cal}_{tag}.json")],
                               capture_output=True, text=True, check=True).stdout.strip()
            print(f"localize {cal} {tag}: {r}")
    print(f"work directory: {w}")


if __name__ == "__main__":
    main()
