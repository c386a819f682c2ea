#!/usr/bin/python3
"""Peer for the head coils: MNE-Python's own cHPI fit (mne.chpi.compute_chpi_locs: a
1 cm grid of guesses, then a magnetic-dipole fit per coil with COBYLA) of the same
head-coil couplings, given the TRUE sensor positions, against opmloc's joint estimate,
which does not know them (48 sensors, five head coils guessed 15 mm off, 200 fT/sqrt(Hz)).

Usage: bench/head_coils_vs_mne.py [path/to/opmloc] [draws]
Prints per draw and in total: RMS head-coil error (um) and seconds of both. opmloc's
errors are measured after a rigid fit of its sensors to the truth (its frame is the
network's own); MNE's directly (it is handed the true frame)."""
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np



def run(binary, *args):
    subprocess.run([binary, *args, "-q"], check=True)


def rigid_fit(src, dst):
    """R, t minimizing |R src + t - dst| (Kabsch)."""
    a, b = src.mean(0), dst.mean(0)
    U, _, Vt = np.linalg.svd((src - a).T @ (dst - b))
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, b - R @ a


def mne_fit(truth, couplings, guesses):
    """All head coils at once with mne.chpi.compute_chpi_locs on the true sensors, over
    the channels every coil was measured on (dev_head_t = identity: head == device)."""
    import mne
    import opmloc.mne  # the MNE export's make_info: the true sensors into an mne.Info
    poses = {"sensors": [dict(s, status="ok") for s in truth["sensors"]]}
    info = opmloc.mne.make_info(poses, 1000.0)
    for ch in info["chs"]:  # the simulation's sensors are points: give MNE the same model
        ch["coil_type"] = mne.io.constants.FIFF.FIFFV_COIL_POINT_MAGNETOMETER
    coils = list(guesses)
    cols = {c: {} for c in coils}
    for m in couplings["measurements"]:
        if m["source"] in cols:
            for k, ax in enumerate("XYZ"):
                cols[m["source"]][f"{m['receiver']}-{ax}"] = m["coupling"][k][0]
    names = [n for n in info["ch_names"] if all(n in cols[c] for c in coils)]
    sub = mne.pick_info(info, mne.pick_channels(info["ch_names"], names, ordered=True))
    K = len(coils)
    montage = mne.channels.make_dig_montage(hpi=np.array([guesses[c] for c in coils]), coord_frame="head")
    with sub._unlock():
        sub["dig"] = list(montage.dig)
        sub["hpi_results"] = [dict(dig_points=list(montage.dig), order=np.arange(1, K + 1), used=np.arange(1, K + 1),
                                   moments=np.zeros((K, 3)), goodness=np.ones(K), good_limit=0.98,
                                   dist_limit=0.005, accept=1, coord_trans=sub["dev_head_t"])]
    proj = mne.Projection(data=dict(col_names=names, row_names=None, nrow=0, ncol=len(names),
                                    data=np.zeros((0, len(names)))), active=False, desc="none", kind=1,
                          explained_var=None)
    slopes = np.array([[[cols[c][n] for n in names] for c in coils]])
    locs = mne.chpi.compute_chpi_locs(sub, dict(times=np.zeros(1), slopes=slopes, proj=proj),
                                      too_close="info", verbose="error")
    return {c: locs["rrs"][0, k] for k, c in enumerate(coils)}


def draw(binary, seed, tmp):
    t = lambda n: os.path.join(tmp, n)
    run(binary, "layout", "--preset", "adult48", "--head-coils", "5", "--head-guess-mm", "15",
        "--seed", str(seed), "--output", t("nom.json"), "--truth", t("truth.json"))
    run(binary, "couplings", "--layout", t("truth.json"), "--seed", str(seed), "--noise-density", "200e-15",
        "--window", "0.5", "--output", t("c.json"))
    t0 = time.perf_counter()
    run(binary, "localize", "--layout", t("nom.json"), "--couplings", t("c.json"), "--output", t("p.json"))
    t_opm = time.perf_counter() - t0
    truth, nom, poses = (json.load(open(t(n))) for n in ("truth.json", "nom.json", "p.json"))
    couplings = json.load(open(t("c.json")))
    true_hc = {h["id"]: np.array(h["position"]) for h in truth["head_coils"]}
    # opmloc: its sensors rigidly onto the truth, the same map for its head coils
    est = {s["id"]: np.array(s["position"]) for s in poses["sensors"] if s["status"] == "ok"}
    ids = sorted(est)
    tpos = {s["id"]: np.array(s["position"]) for s in truth["sensors"]}
    R, tr = rigid_fit(np.array([est[i] for i in ids]), np.array([tpos[i] for i in ids]))
    e_opm = [np.linalg.norm(R @ np.array(h["position"]) + tr - true_hc[h["id"]]) for h in poses["head_coils"]]
    guesses = {h["id"]: np.array(h["position"]) for h in nom["head_coils"]}
    t0 = time.perf_counter()
    fits = mne_fit(truth, couplings, guesses)  # dev_head_t is the identity: head == device
    t_mne = time.perf_counter() - t0
    e_mne = [np.linalg.norm(fits[c] - true_hc[c]) for c in true_hc]
    return np.array(e_opm), np.array(e_mne), t_opm, t_mne


def main():
    binary = sys.argv[1] if len(sys.argv) > 1 else "build/opmloc"
    draws = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(binary)), "python"))  # the build's bindings
    all_opm, all_mne, T_opm, T_mne = [], [], 0.0, 0.0
    with tempfile.TemporaryDirectory() as tmp:
        print("draw  opmloc RMS (um)  worst   MNE cHPI RMS (um)  worst   opmloc s  MNE s")
        for k in range(draws):
            e_opm, e_mne, t_opm, t_mne = draw(binary, 100 + k, tmp)
            all_opm += list(e_opm)
            all_mne += list(e_mne)
            T_opm += t_opm
            T_mne += t_mne
            rms = lambda e: 1e6 * np.sqrt(np.mean(np.square(e)))
            print(f"{k:4d}  {rms(e_opm):15.1f}  {1e6 * e_opm.max():6.1f}   {rms(e_mne):17.1f}  "
                  f"{1e6 * e_mne.max():6.1f}   {t_opm:8.2f}  {t_mne:5.2f}")
    a, b = np.array(all_opm), np.array(all_mne)
    print(f"all   opmloc (sensors unknown, whole network) RMS {1e6 * np.sqrt(np.mean(a * a)):.1f} um, "
          f"worst {1e6 * a.max():.1f} um, {T_opm:.2f} s")
    print(f"      MNE cHPI (true sensors given, head coils only) RMS {1e6 * np.sqrt(np.mean(b * b)):.1f} um, "
          f"worst {1e6 * b.max():.1f} um, {T_mne:.2f} s")
    print(f"      error ratio opmloc / MNE = {np.sqrt(np.mean(a * a) / np.mean(b * b)):.3f}")


if __name__ == "__main__":
    main()
