"""From a FIF recording to a dipole fit with opmloc's sensor poses (docs/tutorial.md).

1. A helmet of 24 tri-axial OPMs with 3 head coils (nasion, LPA, RPA): the nominal
   layout (the helmet design) and the truth (the helmet as it sits on this head).
2. The localization acquisition, simulated, written as a FIF file as a vendor's system
   writes it (vendor channel names, a trigger channel, the emitters' channels at the rail).
3. The FIF read with MNE, demodulated (opmloc.mne.demodulate) and localized: every
   sensor's pose, the head coils and the device -> head transform.
4. An MNE forward model (sphere) and a dipole fit of an evoked field with those poses,
   beside the same fit with the nominal poses: how far each lands from the true dipole.

Run: PYTHONPATH=build/python /usr/bin/python3 examples/fif_to_dipole.py [OUTPUT_DIR]
(without OUTPUT_DIR the files go to a temporary directory, removed at the end)
"""
import os
import shutil
import sys
import tempfile

import mne
import numpy as np

import opmloc
import opmloc.mne

mne.set_log_level("ERROR")
out = sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="opmloc_tutorial_")
os.makedirs(out, exist_ok=True)

# 1. The helmet, nominal and true, with the vendor's channel names.
nominal, truth = opmloc.layout("adult24", head_coils=3, seed=4)
for lay in (nominal, truth):
    for s in lay["sensors"]:
        s["channels"] = [f"{s['id']}_b{a}" for a in "xyz"]

# 2. The acquisition (each sensor and head coil emits in turn), as the drive program says,
#    and the FIF file a vendor system would write: 1 s of baseline, then a trigger.
protocol = dict(protocol="fdm", ambient="shielded", duration_per_source=0.2)
schedule = opmloc.schedule(truth, **protocol, output=os.path.join(out, "schedule.json"))
samples, rec = opmloc.simulate(truth, **protocol, seed=9)
assert [s["source"] for s in schedule["spans"]] == [s["source"] for s in rec["schedule"]]
fs = rec["sample_rate"]
names = {(s["id"], k): n for s in truth["sensors"] for k, n in enumerate(s["channels"])}
ch_names = [names[(c["sensor"], c["axis"])] for c in rec["channels"]]
pre = int(fs)
data = np.concatenate([np.zeros((len(ch_names), pre)), np.nan_to_num(samples, nan=6e-9).T], axis=1)
stim = (np.arange(data.shape[1]) >= pre)[None, :] * 5.0
info = mne.create_info(ch_names + ["STI101"], fs, ["mag"] * len(ch_names) + ["stim"])
fif = os.path.join(out, "sub-01_localizer_raw.fif")
mne.io.RawArray(np.concatenate([data, stim]), info).save(fif, overwrite=True)

# 3. The recording as it reaches the lab: read, demodulated, localized.
raw = mne.io.read_raw_fif(fif)
couplings = opmloc.mne.demodulate(raw, nominal, os.path.join(out, "schedule.json"), trigger="STI101")
poses = opmloc.localize(nominal, couplings)
p_true = np.array([s["position"] for s in truth["sensors"]])
a, t = poses["position"] - poses["position"].mean(0), p_true - p_true.mean(0)  # a rigid fit (Kabsch) onto the truth
U, _, Vt = np.linalg.svd(a.T @ t)
R = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
shape_err = np.linalg.norm(a @ R.T - t, axis=1)
print(f"localized {poses['status'].count('ok')}/{len(poses['id'])} sensors from {len(couplings['source'])} "
      f"couplings; head coils {poses['head_coils']['label']}; RMS shape error {np.sqrt(np.mean(shape_err ** 2)) * 1e6:.0f} um "
      f"(rigidly aligned)")


def poses_of_layout(layout):
    """A poses document holding a layout's own poses (the truth, or the nominal guess),
    with the device -> head transform of its head coils."""
    doc = {"format": "opmloc.poses/1", "sensors": [
        {"id": s["id"], "status": "ok", "position": s["position"], "axes": s["axes"], "channels": s["channels"]}
        for s in layout["sensors"]]}
    fid = {h["label"]: np.asarray(h["position"]) for h in layout["head_coils"] if "label" in h}
    doc["device_to_head"] = mne.transforms.get_ras_to_neuromag_trans(fid["nasion"], fid["lpa"], fid["rpa"]).tolist()
    doc["head_coils"] = [dict(h, status="ok") for h in layout["head_coils"]]
    return doc


# 4. An evoked field of one dipole (head frame), recorded by the true sensors; fitted with
#    a sphere model and opmloc's poses (info of make_info: dev_head_t from the head coils),
#    and with the nominal poses.
sfreq = raw.info["sfreq"]
info_true = opmloc.mne.make_info(poses_of_layout(truth), sfreq, layout=truth)
info_opmloc = opmloc.mne.make_info(poses, sfreq, layout=nominal)
info_nominal = opmloc.mne.make_info(poses_of_layout(nominal), sfreq, layout=nominal)
sphere = mne.make_sphere_model(r0=(0.0, 0.0, 0.0), head_radius=0.07)   # inside the sensors (>= 7.6 cm)
r_dip = np.array([[0.02, 0.01, 0.05]])                     # m, head frame
q_dip = np.array([[0.0, 1.0, 0.0]])                        # tangential to the sphere
dip = mne.Dipole(np.zeros(1), r_dip, np.array([30e-9]), q_dip, np.ones(1))  # 30 nA m
fwd, stc = mne.make_forward_dipole(dip, sphere, info_true)
b = fwd["sol"]["data"] @ stc.data[:, 0]                    # T per channel (fixed orientation)
rng = np.random.default_rng(1)
noise = 20e-15 * rng.standard_normal(b.size)                # 20 fT white noise per channel
cov = mne.make_ad_hoc_cov(info_opmloc, std=dict(mag=20e-15))
errors = {}
for label, info_fit in (("true poses", info_true), ("opmloc poses", info_opmloc), ("nominal poses", info_nominal)):
    evoked = mne.EvokedArray((b + noise)[:, None], info_fit, tmin=0.0)
    fit, _ = mne.fit_dipole(evoked, cov, sphere, verbose="ERROR")
    errors[label] = np.linalg.norm(fit.pos[0] - r_dip[0])
    print(f"dipole fit with the {label}: {errors[label] * 1e3:.2f} mm from the true dipole, "
          f"GOF {fit.gof[0]:.1f} %")
# opmloc's poses bring the fit within ~1 mm (the noise alone: the true poses' fit), the
# nominal ones leave it a centimetre off
assert errors["opmloc poses"] < 2e-3 and errors["opmloc poses"] < errors["nominal poses"] / 4, errors
if len(sys.argv) > 1:
    print(f"files in {out}")
else:
    shutil.rmtree(out)
