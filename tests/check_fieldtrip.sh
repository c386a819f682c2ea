#!/usr/bin/env bash
# FieldTrip users load the grad export in Octave: the struct's fields, sizes and units,
# balance / type / coordsys as FieldTrip expects them (ft_datatype_sens, ft_senstype),
# the head coils as grad.fid and the device -> head transform, the head frame on request
# ('neuromag'), and the calibration: chanori = coilori = the calibrated sensing axes,
# tra = diag(gain), within 0.1 deg RMS and 0.3 % RMS of the truth of a miscalibrated
# 32-sensor helmet localized with --calibrate full.
set -euo pipefail
bin="$1"; dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
"$bin" layout --preset adult16 --head-coils 4 --output "$dir/nom0.json" --truth "$dir/truth.json" -q
/usr/bin/python3 - "$dir" <<'PY'  # the vendor's channel names, with dashes
import json, sys
L = json.load(open(sys.argv[1] + "/nom0.json"))
for s in L["sensors"]:
    s["channels"] = ["FL-" + s["id"][1:] + "-b" + a for a in "xyz"]
json.dump(L, open(sys.argv[1] + "/nom.json", "w"))
PY
"$bin" couplings --layout "$dir/truth.json" --output "$dir/c.json" -q
"$bin" localize --layout "$dir/nom.json" --couplings "$dir/c.json" --output "$dir/p.json" -q
"$bin" export --poses "$dir/p.json" --layout "$dir/nom.json" --format fieldtrip --output "$dir/grad.mat" -q
"$bin" export --poses "$dir/p.json" --layout "$dir/nom.json" --format fieldtrip --frame head --output "$dir/grad_head.mat" -q
# The calibrated helmet.
"$bin" layout --preset adult32 --miscalibrate gain=0.03,moment=0.03,axis_deg=2,coil_axis_deg=2 --seed 19 \
  --output "$dir/cnom.json" --truth "$dir/ctruth.json" -q
"$bin" couplings --layout "$dir/ctruth.json" --noise-density 2e-13 --window 0.5 --seed 5 --output "$dir/cc.json" -q
"$bin" localize --layout "$dir/cnom.json" --couplings "$dir/cc.json" --calibrate full --output "$dir/cp.json" -q
"$bin" export --poses "$dir/cp.json" --layout "$dir/cnom.json" --format fieldtrip --output "$dir/cgrad.mat" -q
/usr/bin/python3 - "$dir" <<'PY'
import json, sys
import numpy as np
d = sys.argv[1]
p = json.load(open(d + "/p.json"))
with open(d + "/expect.m", "w") as f:
    ok = [s for s in p["sensors"] if s["status"] == "ok"]
    f.write("first = [%r %r %r];\n" % tuple(ok[0]["position"]))
    f.write("nas = [%r %r %r];\n" % tuple(p["head_coils"][0]["position"]))
    f.write("nchan = %d;\n" % (3 * len(ok)))
# The truth of the calibrated helmet in the estimate's frame (a rigid fit of the cells),
# and the poses file's own calibration, per channel.
cp, T = json.load(open(d + "/cp.json")), json.load(open(d + "/ctruth.json"))
assert all(s["status"] == "ok" for s in cp["sensors"])
est = np.array([s["position"] for s in cp["sensors"]])
tru = np.array([s["position"] for s in T["sensors"]])
a, b = est - est.mean(0), tru - tru.mean(0)
U, _, Vt = np.linalg.svd(b.T @ a)
R = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt  # truth ~ R est
axes, gains, cal_axes, cal_gains = [], [], [], []
for s, t in zip(cp["sensors"], T["sensors"]):
    m = np.array(t.get("model", T["sensor_model"])["measure_axes"])
    Rt = np.array(t["axes"]).T  # columns: the sensor's x, y, z in the helmet frame
    axes += [R.T @ (Rt @ v) for v in m]
    gains += list(t.get("gains", [1.0] * len(m)))
    cal_axes += s["calibration"]["sensing_axes"]
    cal_gains += s["calibration"]["gains"]
mat = lambda v: "[" + "; ".join(" ".join(repr(float(x)) for x in row) for row in np.atleast_2d(np.array(v))) + "]"
with open(d + "/cexpect.m", "w") as f:
    for name, v in (("true_axes", axes), ("true_gains", gains), ("cal_axes", cal_axes), ("cal_gains", cal_gains)):
        f.write("%s = %s;\n" % (name, mat(v)))
PY
cd "$dir"
octave-cli --no-gui --eval "
expect; cexpect;
true_gains = true_gains(:); cal_gains = cal_gains(:);
load('grad.mat');
check = @(c, what) assert(c, ['fieldtrip export: ' what]);
check(iscellstr(grad.label) && numel(grad.label) == nchan, 'label');
check(isequal(size(grad.chanpos), [nchan 3]) && isequal(size(grad.chanori), [nchan 3]), 'chanpos/chanori size');
check(max(abs(sqrt(sum(grad.chanori.^2, 2)) - 1)) < 1e-9, 'unit orientations');
check(isequal(grad.coilori, grad.chanori) && isequal(grad.coilpos, grad.chanpos), 'one coil per channel');
check(isequal(size(grad.tra), [nchan nchan]) && strcmp(grad.unit, 'm'), 'tra / unit');
check(isequal(grad.tra, eye(nchan)), 'tra without calibration: identity');
check(isstruct(grad.balance) && strcmp(grad.balance.current, 'none'), 'balance.current none');
check(strcmp(grad.type, 'meg'), 'type meg (what ft_senstype counts as MEG)');
check(strcmp(grad.coordsys, 'dewar'), 'coordsys dewar');
check(all(strcmp(grad.chantype, 'megmag')) && all(strcmp(grad.chanunit, 'T')), 'chantype / chanunit');
check(max(abs(grad.chanpos(1, :) - first)) < 1e-9, 'first position');
check(strcmp(grad.label{1}, 'FL-001-bx') && strcmp(grad.label{3}, 'FL-001-bz'), 'vendor channel names');
check(iscellstr(grad.status) && numel(grad.pos_std) == nchan, 'status / pos_std');
check(isequal(grad.fid.label(1:3)', {'NAS', 'LPA', 'RPA'}) && isequal(size(grad.fid.pos), [4 3]), 'fid');
check(max(abs(grad.fid.pos(1, :) - nas)) < 1e-9, 'nasion position');
R = device_to_head(1:3, 1:3);
check(norm(R' * R - eye(3)) < 1e-9 && abs(det(R) - 1) < 1e-9, 'device_to_head rotation');
h = device_to_head * [nas 1]';
check(abs(h(1)) < 1e-9 && abs(h(3)) < 1e-9 && h(2) > 0, 'nasion on the head frame y axis');
dev = grad;
load('grad_head.mat');
check(strcmp(grad.coordsys, 'neuromag') && strcmp(grad.fid.coordsys, 'neuromag'), 'head frame: coordsys neuromag');
hp = (device_to_head * [dev.chanpos ones(nchan, 1)]')';
check(max(max(abs(grad.chanpos - hp(:, 1:3)))) < 1e-12 && max(max(abs(grad.chanori - dev.chanori * R'))) < 1e-12, ...
      'head frame: positions and axes through device_to_head');
check(abs(grad.fid.pos(1, 1)) < 1e-9 && abs(grad.fid.pos(1, 3)) < 1e-9, 'head frame: nasion on the y axis');
load('cgrad.mat');
n = rows(cal_axes);
check(isequal(size(grad.chanori), [n 3]) && max(max(abs(grad.chanori - cal_axes))) < 1e-12, 'chanori = calibration.sensing_axes');
check(isequal(grad.coilori, grad.chanori), 'coilori = chanori');
check(max(abs(diag(grad.tra) - cal_gains)) < 1e-15 && nnz(grad.tra - diag(diag(grad.tra))) == 0, 'tra = diag(calibration.gains)');
ang = acosd(min(1, sum(grad.chanori .* true_axes, 2)));
axis_rms = sqrt(mean(ang .^ 2)); gain_rms = sqrt(mean((diag(grad.tra) ./ true_gains - 1) .^ 2));
check(axis_rms < 0.1, sprintf('chanori %.4f deg RMS from the truth', axis_rms));
%% The gains' common scale is fixed by the priors only (docs/calibration.md, weak modes):
%% beside it within 0.3 %; in all within twice the posterior std that grad.gain_std gives.
r = diag(grad.tra) ./ true_gains - 1; rest_rms = std(r, 1); std_rms = sqrt(mean(grad.gain_std .^ 2));
check(rest_rms < 0.003, sprintf('diag(tra) beside the common scale %.4f %% RMS from the truth', 100 * rest_rms));
check(gain_rms < 2 * std_rms, sprintf('diag(tra) %.4f %% RMS from the truth, posterior std %.4f %%', 100 * gain_rms, 100 * std_rms));
printf('1 passed, 0 failed: Octave loads grad (%d channels; balance, type, coordsys dewar / neuromag); calibrated chanori %.4f deg RMS, diag(tra) %.4f %% RMS (common scale %.4f %%, the rest %.4f %%, posterior std %.4f %%) from the truth\n', nchan, axis_rms, 100 * gain_rms, 100 * mean(r), 100 * rest_rms, 100 * std_rms);
" 2>&1 | grep -v "ignoring const execution_exception"
test "${PIPESTATUS[0]}" -eq 0
# MNE's FieldTrip reader (the channel part of read_raw_fieldtrip; Debian's MNE lacks
# pymatreader for the whole call) places every channel at chanpos along the calibrated chanori.
/usr/bin/python3 - "$dir" <<'PY'
import sys, warnings
import numpy as np, scipy.io
from mne.io.fieldtrip.utils import _create_info
from mne.transforms import rotation3d_align_z_axis
g = scipy.io.loadmat(sys.argv[1] + "/cgrad.mat", simplify_cells=True)["grad"]
with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # "without an info dict from the original file": the point here
    info = _create_info({"label": list(g["label"]), "fsample": 1000.0, "grad": g}, None)
loc = np.array([c["loc"] for c in info["chs"]])
assert np.abs(loc[:, :3] - g["chanpos"]).max() < 1e-12, "MNE: positions"
# MNE's reader replaces an orientation whose frame fails its own precision check (an axis
# within round-off of -z) by the identity: those channels are MNE's, not the export's.
def mne_frames(v):
    try:
        rotation3d_align_z_axis(v)
        return True
    except AssertionError:
        return False
good = np.array([mne_frames(v) for v in g["chanori"]])
assert good.sum() >= len(good) - 2, "MNE: %d channels without a frame" % (len(good) - good.sum())
assert np.abs(loc[good, 9:12] - g["chanori"][good]).max() < 1e-12, "MNE: sensing axes"
assert all(c["unit"] == 112 for c in info["chs"]), "MNE: tesla"  # FIFF_UNIT_T
print("MNE's FieldTrip reader: %d channels at chanpos along the calibrated chanori" % len(info["chs"]))
PY
