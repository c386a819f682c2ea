"""`opmloc clean` end to end on FIF: a miscalibrated 32-sensor helmet behind low-passes and
a delay, a ~1 pT brain source, fdm drives; its drive-free twin (same seed). The cleaned
file must read in MNE with its annotations; outside the annotated samples the residual
against the twin must be <= 0.35 x the twin's rms in 1-95 Hz and >= 3 x better than MNE's
notch_filter at the carriers; the brain in 1-14 Hz within 1 %; the input unchanged;
opmloc.mne.clean must give the same samples as the command.

Run: PYTHONPATH=build/python OPMLOC_BINARY=build/opmloc /usr/bin/python3 tests/clean_test.py
"""
import hashlib
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

import mne
import opmloc.mne

BIN = os.environ.get("OPMLOC_BINARY", "build/opmloc")
mne.set_log_level("ERROR")


def run(*args):
    subprocess.run([BIN, "--quiet", *args], check=True)


def to_raw(rec_dir, names, first_samp):
    """The recording as an MNE Raw (float32 FIF storage), one sample of lead-in with the
    trigger low, then the trigger high from the schedule's time 0."""
    x = np.load(os.path.join(rec_dir, "samples.npy"))
    meta = json.load(open(os.path.join(rec_dir, "recording.json")))
    x = np.nan_to_num(x, nan=6e-9)  # a blind emitter sits at the rail
    x = np.vstack([x[:1], x])
    stim = np.ones((x.shape[0], 1)) * 5.0
    stim[0] = 0.0
    info = mne.create_info(names + ["STI101"], meta["sample_rate"], ["mag"] * len(names) + ["stim"])
    raw = mne.io.RawArray(np.hstack([x, stim]).T, info, first_samp=first_samp)
    raw.set_meas_date(1.7e9)
    return raw, meta


def bandpass(x, fs, lo, hi):
    X = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(x.shape[0], 1 / fs)
    X[(f < lo) | (f > hi)] = 0
    return np.fft.irfft(X, n=x.shape[0], axis=0)


def annotated_mask(raw):
    m = np.zeros((raw.n_times, len(raw.ch_names)), bool)
    idx = {n: i for i, n in enumerate(raw.ch_names)}
    for a in raw.annotations:
        if not a["description"].startswith("BAD_"):
            continue
        s0 = int(round((a["onset"] - raw.first_time) * raw.info["sfreq"]))
        s1 = s0 + int(round(a["duration"] * raw.info["sfreq"]))
        for ch in a["ch_names"]:
            m[max(s0, 0):s1, idx[ch]] = True
    return m


def residual(y, twin, mask, fs):
    d = np.where(mask, 0.0, y - twin)
    d95, t95 = bandpass(d, fs, 1, 95), bandpass(twin, fs, 1, 95)
    return np.sqrt(np.mean(d95[~mask] ** 2)), np.sqrt(np.mean(t95[~mask] ** 2))


def main():
    tmp = tempfile.mkdtemp(prefix="opmloc_clean_")
    p = lambda *a: os.path.join(tmp, *a)
    run("layout", "--preset", "adult32", "--output", p("nominal.json"), "--truth", p("true.json"), "--seed", "5",
        "--miscalibrate", "gain=0.03,moment=0.03,axis_deg=2,coil_axis_deg=2")
    common = ["--layout", p("true.json"), "--protocol", "fdm", "--seed", "9", "--bandwidth-hz", "100,300",
              "--delay-ms", "1.5", "--brain-field", "1e-12"]
    run("simulate", *common, "--ambient", "shielded", "--output", p("rec"))
    run("simulate", *common, "--ambient", "shielded", "--without-drives", "--output", p("twin"))
    run("simulate", *common, "--ambient", "none", "--noise-density", "0", "--corner-frequency", "0", "--without-drives",
        "--output", p("brain"))
    layout = json.load(open(p("nominal.json")))
    names = [f"{s['id']}-{a}" for s in layout["sensors"] for a in "XYZ"]
    for s in layout["sensors"]:
        s["channels"] = [f"{s['id']}-{a}" for a in "XYZ"]
    json.dump(layout, open(p("layout_ch.json"), "w"))
    raw, meta = to_raw(p("rec"), names, first_samp=1234)
    raw.save(p("rec_raw.fif"), fmt="single")
    twin = np.load(p("twin", "samples.npy"))
    brain = np.load(p("brain", "samples.npy"))
    twin, brain = np.vstack([twin[:1], twin]), np.vstack([brain[:1], brain])
    digest = hashlib.sha256(open(p("rec_raw.fif"), "rb").read()).hexdigest()

    run("clean", p("rec_raw.fif"), "--layout", p("layout_ch.json"), "--schedule", p("rec", "schedule.json"),
        "--trigger", "STI101", "--output", p("clean_raw.fif"))
    assert hashlib.sha256(open(p("rec_raw.fif"), "rb").read()).hexdigest() == digest, "the input changed"
    clean = mne.io.read_raw_fif(p("clean_raw.fif"), preload=True)
    orig = mne.io.read_raw_fif(p("rec_raw.fif"), preload=True)
    assert clean.first_samp == orig.first_samp and clean.ch_names == orig.ch_names
    assert np.array_equal(clean.get_data(picks="STI101"), orig.get_data(picks="STI101")), "the trigger changed"
    fs = raw.info["sfreq"]
    mask = annotated_mask(clean)
    # Every emitter's own channels annotated over each of its spans.
    sched = json.load(open(p("rec", "schedule.json")))
    for span in sched["spans"]:
        own = [f"{span['source']}-{a}" for a in "XYZ"]
        if own[0] not in names:
            continue
        ok = any(a["description"].startswith("BAD_") and set(own) <= set(a["ch_names"]) and
                 a["onset"] - clean.first_time <= span["t_start"] + 1 / fs + 1e-6 and
                 a["onset"] - clean.first_time + a["duration"] >= span["t_stop"] + 1 / fs - 1e-6
                 for a in clean.annotations)
        assert ok, f"{span['source']}: its span is not annotated"
    meg = mne.pick_types(clean.info, meg=True)
    y = clean.get_data(picks=meg).T
    r_clean, ref = residual(y, twin, mask[:, meg], fs)
    carriers = sorted({d["frequency"] for s in sched["spans"] for d in s["drives"]})
    notched = orig.copy().notch_filter(carriers, picks="mag").get_data(picks=meg).T
    r_notch, _ = residual(notched, twin, mask[:, meg], fs)
    b14 = bandpass(np.where(mask[:, meg], 0, brain), fs, 1, 14)
    c14 = bandpass(np.where(mask[:, meg], 0, y), fs, 1, 14)
    t14 = bandpass(np.where(mask[:, meg], 0, twin), fs, 1, 14)
    gain = np.sum(c14[~mask[:, meg]] * b14[~mask[:, meg]]) / np.sum(t14[~mask[:, meg]] * b14[~mask[:, meg]])
    print(f"[ clean fif ] residual {r_clean * 1e12:.3f} pT rms in 1-95 Hz = {r_clean / ref:.3f} x the drive-free "
          f"{ref * 1e12:.3f} pT; notch_filter at {len(carriers)} carriers: {r_notch / ref:.2f} x "
          f"({r_notch / r_clean:.1f} x worse); brain in 1-14 Hz x {gain:.5f}; {len(clean.annotations)} annotations")
    assert r_clean <= 0.35 * ref, r_clean / ref
    assert r_notch >= 3 * r_clean, r_notch / r_clean
    assert abs(gain - 1) <= 0.01, gain
    # The Python API: the same samples as the command (float32 storage apart).
    api = opmloc.mne.clean(orig, p("layout_ch.json"), p("rec", "schedule.json"), trigger="STI101")
    assert np.allclose(api.get_data(picks=meg), clean.get_data(picks=meg), rtol=0, atol=1e-15)
    assert len(api.annotations) == len(clean.annotations)
    assert np.array_equal(orig.get_data(), mne.io.read_raw_fif(p("rec_raw.fif"), preload=True).get_data())
    # An MNE pipeline: annotations reject the emitters' samples, filter, epoch.
    filtered = api.copy().filter(1, 40, picks="mag")
    events = mne.make_fixed_length_events(filtered, duration=0.5)
    kept = mne.Epochs(filtered, events, tmin=0, tmax=0.4, baseline=None, reject_by_annotation=True, preload=True)
    every = mne.Epochs(filtered, events, tmin=0, tmax=0.4, baseline=None, reject_by_annotation=False, preload=True)
    assert len(every) == len(events) and len(kept) < len(every)
    print(f"[ clean fif ] ok; epochs: {len(kept)} of {len(every)} clear of every BAD_ annotation")
    fil_input(p, orig, clean, names, layout, meg)


def fil_input(p, orig, clean, names, layout, meg):
    """The same recording as a FIL/BIDS one (fT, big-endian float32, one channel marked
    bad): `clean` writes a new FIF whose samples and annotations are those of the FIF
    input's clean, with the layout's positions as loc; the three input files unchanged."""
    root = p("sub-01_task-loc")
    x = orig.get_data().T
    units = np.array([1e15] * len(names) + [1.0])
    (x * units).astype(">f4").tofile(root + "_meg.bin")
    bad = names[-1]  # a layout channel: left as it is, and listed as bad
    with open(root + "_channels.tsv", "w") as f:
        f.write("name\ttype\tunits\tstatus\n")
        for n in names:
            f.write(f"{n}\tMEGMAG\tfT\t{'bad' if n == bad else 'good'}\n")
        f.write("STI101\tTRIG\tV\tgood\n")
    with open(root + "_meg.json", "w") as f:
        json.dump({"SamplingFrequency": orig.info["sfreq"], "PowerLineFrequency": 50}, f)
    digests = {e: hashlib.sha256(open(root + e, "rb").read()).hexdigest() for e in ("_meg.bin", "_channels.tsv", "_meg.json")}
    run("clean", root + "_meg.bin", "--layout", p("layout_ch.json"), "--schedule", p("rec", "schedule.json"),
        "--trigger", "STI101", "--output", p("clean_fil_raw.fif"))
    for e, d in digests.items():
        assert hashlib.sha256(open(root + e, "rb").read()).hexdigest() == d, f"{e} changed"
    got = mne.io.read_raw_fif(p("clean_fil_raw.fif"), preload=True)
    assert got.ch_names == clean.ch_names and got.info["bads"] == [bad], (got.ch_names[:3], got.info["bads"])
    assert got.info["sfreq"] == clean.info["sfreq"] and got.info["line_freq"] == 50
    assert mne.pick_types(got.info, meg=True, exclude=[]).tolist() == meg.tolist(), "the magnetometers"
    assert got.get_channel_types()[-1] == "stim"
    # The same cleaned samples (the bad channel's sensor apart: the bad axis not cleaned,
    # the sensor's response identified without it), float32 storage apart.
    sid = bad.rsplit("-", 1)[0]
    good = [k for k in meg if not got.ch_names[k].startswith(sid + "-")]
    np.testing.assert_allclose(got.get_data(picks=good), clean.get_data(picks=good), rtol=0, atol=2e-15)
    k_bad = got.ch_names.index(bad)
    np.testing.assert_allclose(got.get_data(picks=[k_bad]), orig.get_data(picks=[k_bad]), rtol=1e-6, atol=1e-18)
    # The same annotations (FIF onsets count from the file's first sample, here 0).
    def listed(raw):
        return [(a["onset"] - raw.first_time, a["duration"], a["description"], tuple(a["ch_names"]))
                for a in raw.annotations if not any(c.startswith(sid + "-") for c in a["ch_names"])]
    want, have = listed(clean), listed(got)
    assert len(have) == len(want) and all(h[2:] == w[2:] and abs(h[0] - w[0]) < 1e-4 and abs(h[1] - w[1]) < 1e-4
                                          for h, w in zip(have, want)), (have[:2], want[:2])
    # loc: the layout's nominal position and sensing axis (ez) of each magnetometer.
    sensors = {s["id"]: s for s in layout["sensors"]}
    ch = got.info["chs"][0]
    s0 = sensors[names[0].rsplit("-", 1)[0]]
    np.testing.assert_allclose(ch["loc"][:3], s0["position"], atol=1e-6)
    assert abs(np.linalg.norm(ch["loc"][9:12]) - 1) < 1e-6 and abs(np.dot(ch["loc"][3:6], ch["loc"][9:12])) < 1e-6
    print(f"[ clean fil ] {len(got.ch_names)} channels, {len(have)} annotations, bads {got.info['bads']}: "
          f"the FIF input's clean, within float32")


if __name__ == "__main__":
    sys.exit(main())
