"""`opmloc track` of a vendor file: a 16-sensor helmet with three external coil sets nods
for 3 s; the same recording as a directory and as a FIF (float32, a trigger, a first
sample that is not 0) must track alike, from the command (--schedule, --trigger) and from
opmloc.mne.track; a vendor file without its schedule is refused naming it.

Run: PYTHONPATH=build/python OPMLOC_BINARY=build/opmloc /usr/bin/python3 tests/track_vendor_test.py
"""
import csv
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

import mne
import opmloc
import opmloc.mne

BIN = os.environ.get("OPMLOC_BINARY", "build/opmloc")
mne.set_log_level("ERROR")


def run(*args, check=True):
    return subprocess.run([BIN, "--quiet", *args], check=check, capture_output=True, text=True)


def positions(path):
    rows = list(csv.DictReader(open(path), delimiter="\t"))
    return np.array([[float(r[c]) for c in ("px", "py", "pz")] for r in rows]), [r["status"] for r in rows]


def main():
    tmp = tempfile.mkdtemp(prefix="opmloc_track_vendor_")
    p = lambda *a: os.path.join(tmp, *a)
    run("layout", "--preset", "adult16", "--external-sources", "3", "--output", p("nominal.json"), "--truth",
        p("true.json"), "--seed", "4")
    run("simulate", "--layout", p("true.json"), "--motion", "nod", "--duration", "3", "--output", p("rec"))
    layout = json.load(open(p("nominal.json")))
    names = [f"{s['id']}-{a}" for s in layout["sensors"] for a in "XYZ"]
    for s in layout["sensors"]:
        s["channels"] = [f"{s['id']}-{a}" for a in "XYZ"]
    json.dump(layout, open(p("layout_ch.json"), "w"))
    x = np.load(p("rec", "samples.npy"))
    meta = json.load(open(p("rec", "recording.json")))
    x = np.vstack([x[:1], np.nan_to_num(x, nan=6e-9)])  # one sample of lead-in, trigger low
    stim = np.full((x.shape[0], 1), 5.0)
    stim[0] = 0.0
    info = mne.create_info(names + ["STI101"], meta["sample_rate"], ["mag"] * len(names) + ["stim"])
    raw = mne.io.RawArray(np.hstack([x, stim]).T, info, first_samp=777)
    raw.save(p("rec_raw.fif"), fmt="single")

    run("track", "--layout", p("nominal.json"), "--recording", p("rec"), "--output", p("dir.tsv"))
    run("track", "--layout", p("layout_ch.json"), "--recording", p("rec_raw.fif"), "--schedule",
        p("rec", "schedule.json"), "--trigger", "STI101", "--output", p("fif.tsv"))
    a, sa = positions(p("dir.tsv"))
    b, sb = positions(p("fif.tsv"))
    assert a.shape == b.shape, (a.shape, b.shape)
    d = np.abs(a - b).max()
    print(f"[ track fif ] {len(a)} rows; directory against FIF: max position difference {d * 1e6:.3f} um; "
          f"ok {sb.count('ok')} of {len(sb)}")
    assert d < 5e-6, d  # float32 storage of the samples only
    assert sb.count("ok") == len(sb)

    t = opmloc.mne.track(mne.io.read_raw_fif(p("rec_raw.fif"), preload=True), p("layout_ch.json"),
                         p("rec", "schedule.json"), trigger="STI101")
    dp = np.abs(t["position"].reshape(-1, 3) - b).max()
    print(f"[ track fif ] opmloc.mne.track against the command: max position difference {dp:.3g} m")
    assert dp < 1e-9, dp
    single = opmloc.mne.track(mne.io.read_raw_fif(p("rec_raw.fif"), preload=True), p("layout_ch.json"),
                              p("rec", "schedule.json"), trigger="STI101", single_model=True, jobs=1)
    assert single["position"].shape == t["position"].shape

    r = run("track", "--layout", p("layout_ch.json"), "--recording", p("rec_raw.fif"), "--output", p("x.tsv"),
            check=False)
    assert r.returncode == 2 and "schedule" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    try:
        opmloc.mne.track(raw, p("layout_ch.json"), p("rec", "schedule.json"), trigger="STI101", q_position=1e-3)
        raise AssertionError("q_position alone was accepted")
    except opmloc.InputError as e:
        assert "q_position/q_rotation: give both" in str(e), e
    print("[ track fif ] ok")


if __name__ == "__main__":
    sys.exit(main())
