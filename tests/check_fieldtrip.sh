#!/usr/bin/env bash
# FieldTrip users load the grad export in Octave: the struct's fields, sizes and units,
# the head coils as grad.fid and the device -> head transform, all consistent with the
# poses file (positions to 1e-9 m).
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
/usr/bin/python3 - "$dir" <<'PY'
import json, sys
p = json.load(open(sys.argv[1] + "/p.json"))
with open(sys.argv[1] + "/expect.m", "w") as f:
    ok = [s for s in p["sensors"] if s["status"] == "ok"]
    f.write("first = [%r %r %r];\n" % tuple(ok[0]["position"]))
    f.write("nas = [%r %r %r];\n" % tuple(p["head_coils"][0]["position"]))
    f.write("nchan = %d;\n" % (3 * len(ok)))
PY
cd "$dir"
octave-cli --no-gui --eval "
expect;
load('grad.mat');
check = @(c, what) assert(c, ['fieldtrip export: ' what]);
check(iscellstr(grad.label) && numel(grad.label) == nchan, 'label');
check(isequal(size(grad.chanpos), [nchan 3]) && isequal(size(grad.chanori), [nchan 3]), 'chanpos/chanori size');
check(max(abs(sqrt(sum(grad.chanori.^2, 2)) - 1)) < 1e-9, 'unit orientations');
check(isequal(size(grad.tra), [nchan nchan]) && strcmp(grad.unit, 'm'), 'tra / unit');
check(max(abs(grad.chanpos(1, :) - first)) < 1e-9, 'first position');
check(strcmp(grad.label{1}, 'FL-001-bx') && strcmp(grad.label{3}, 'FL-001-bz'), 'vendor channel names');
check(iscellstr(grad.status) && numel(grad.pos_std) == nchan, 'status / pos_std');
check(isequal(grad.fid.label(1:3)', {'NAS', 'LPA', 'RPA'}) && isequal(size(grad.fid.pos), [4 3]), 'fid');
check(max(abs(grad.fid.pos(1, :) - nas)) < 1e-9, 'nasion position');
R = device_to_head(1:3, 1:3);
check(norm(R' * R - eye(3)) < 1e-9 && abs(det(R) - 1) < 1e-9, 'device_to_head rotation');
h = device_to_head * [nas 1]';
check(abs(h(1)) < 1e-9 && abs(h(3)) < 1e-9 && h(2) > 0, 'nasion on the head frame y axis');
printf('1 passed, 0 failed: Octave loads grad (%d channels) with fid and device_to_head\n', nchan);
" 2>&1 | grep -v "ignoring const execution_exception"
test "${PIPESTATUS[0]}" -eq 0
