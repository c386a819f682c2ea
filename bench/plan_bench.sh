#!/usr/bin/env bash
# Acquisition time and achieved / predicted accuracy of `opmloc plan` against sequential
# fdm (one source at a time) at 0.5 s and 0.1 s a source (issue: "Seconds in the helmet").
# usage: bench/plan_bench.sh [PRESETS (adult32 adult64 adult128)] [AMBIENTS (shielded unshielded)]
#        SEQUENTIAL=0 skips the sequential rows (they take minutes on 128 sensors).
# Truth: the nominal helmet flexed (4 mm, 8 deg) and miscalibrated (3 %/3 %/2 deg/2 deg),
# each sensor behind its own low-pass (100-200 Hz) and a 1.2 ms delay, 200 fT/sqrt(Hz);
# every acquisition localized with --calibrate full. One line per run (bench/plan_check.py).
set -euo pipefail
cd "$(dirname "$0")/.."
B=${OPMLOC:-build/opmloc}
PRESETS=${1:-"adult32 adult64 adult128"}
AMBIENTS=${2:-"shielded unshielded"}
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
check() { /usr/bin/python3 bench/plan_check.py "$@"; }
run() {  # name layout-truth nominal schedule-or-empty ambient extra-simulate-args...
  local name=$1 truth=$2 nom=$3 sch=$4 amb=$5; shift 5
  local t0 t1 t2
  t0=$(date +%s.%N)
  if [ -n "$sch" ]; then $B -q simulate --layout "$truth" --schedule "$sch" --output "$W/rec" --ambient "$amb" \
        --bandwidth-hz 100,200 --delay-ms 1.2 --seed 3 "$@"
  else $B -q simulate --layout "$truth" --output "$W/rec" --ambient "$amb" --bandwidth-hz 100,200 --delay-ms 1.2 --seed 3 "$@"; fi
  t1=$(date +%s.%N)
  $B -q demodulate "$W/rec" --output "$W/c.json"
  $B -q localize --layout "$nom" --couplings "$W/c.json" --calibrate full --output "$W/p.json"
  t2=$(date +%s.%N)
  local acq
  acq=$(/usr/bin/python3 -c "import json;r=json.load(open('$W/rec/recording.json'));print(r['samples']/r['sample_rate'])")
  printf '%-9s %-10s %-16s acquisition %6.2f s  (demodulate+localize %5.1f s)  %s\n' "$P" "$amb" "$name" "$acq" \
    "$(echo "$t2 - $t1" | bc)" "$(check "$truth" "$W/p.json" ${sch:+"$sch"})"
  rm -rf "$W/rec"
}
for P in $PRESETS; do
  $B -q layout --preset "$P" --output "$W/nom.json" --truth "$W/true.json" \
     --miscalibrate gain=0.03,moment=0.03,axis_deg=2,coil_axis_deg=2 --seed 11
  for A in $AMBIENTS; do
    t0=$(date +%s.%N)
    $B -q plan --layout "$W/nom.json" --output "$W/plan.json" --calibrate full --ambient "$A" \
       --target-position-um 100 --target-axis-deg 0.1
    printf '%-9s %-10s plan computed in %.1f s\n' "$P" "$A" "$(echo "$(date +%s.%N) - $t0" | bc)"
    run plan "$W/true.json" "$W/nom.json" "$W/plan.json" "$A"
    if [ "${SEQUENTIAL:-1}" = 1 ]; then
      run "sequential 0.5 s" "$W/true.json" "$W/nom.json" "" "$A" --duration-per-source 0.5
      run "sequential 0.1 s" "$W/true.json" "$W/nom.json" "" "$A" --duration-per-source 0.1
    fi
  done
done
