#!/usr/bin/env bash
# Builds the libFuzzer targets (clang-14, ASan + UBSan) in ./build-fuzz and runs each for
# a bounded time on the seed corpus of tests/fuzz/corpus (new inputs go to
# build-fuzz/corpus; the repository's seeds are never modified).
#
# Usage: scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]
#   CI:      scripts/fuzz.sh 30
#   release: OPMLOC_FUZZ_SEED=0 scripts/fuzz.sh 1800   (aim: >= 1e6 executions per parser)
# The mutation seed is fixed (OPMLOC_FUZZ_SEED, default 1), so that CI replays nearly the
# input sequence a longer local run has passed (not exactly: libFuzzer's comparison
# dictionary picks up stack and heap addresses, and the runs part after a few thousand
# inputs). 0 draws a new seed (release fuzzing, to explore further).
# Any finding (crash, sanitizer report, uncaught non-InputError exception, timeout,
# out-of-memory) leaves its reproducer in build-fuzz/findings/<target>/ and makes the
# script exit 1; turn it into a regression test, then fix it.
set -euo pipefail
cd "$(dirname "$0")/.."
SECS="${1:-60}"
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -eq 0 ] && TARGETS=(layout couplings couplings_bin poses schedule npy recording fif fil)

CXX_BIN="${OPMLOC_FUZZ_CXX:-clang++-14}"
command -v "$CXX_BIN" >/dev/null || { echo "fuzz: $CXX_BIN not found (apt install clang-14 libclang-rt-14-dev)" >&2; exit 2; }
source scripts/ccache_env.sh
cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1 -gline-tables-only" $OPMLOC_LAUNCHER \
      -DCMAKE_CXX_COMPILER="$CXX_BIN" -DOPMLOC_FUZZ=ON \
      -DOPMLOC_BUILD_TESTS=OFF -DOPMLOC_BUILD_BENCH=OFF -DOPMLOC_BUILD_PYTHON=OFF >/dev/null
cmake --build build-fuzz -j"${OPMLOC_JOBS:-2}" --target "${TARGETS[@]/#/fuzz_}" >/dev/null

export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:allocator_may_return_null=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
status=0
summary=()
for t in "${TARGETS[@]}"; do
  mkdir -p "build-fuzz/corpus/$t" "build-fuzz/findings/$t"
  dict=()
  case "$t" in layout|couplings|poses|schedule|recording) dict=(-dict=tests/fuzz/json.dict) ;; esac
  log="build-fuzz/findings/$t/fuzz.log"
  if build-fuzz/fuzz/fuzz_"$t" "build-fuzz/corpus/$t" "tests/fuzz/corpus/$t" "${dict[@]}" \
       -seed="${OPMLOC_FUZZ_SEED:-1}" -max_total_time="$SECS" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=2048 -print_final_stats=1 \
       -artifact_prefix="build-fuzz/findings/$t/" >"$log" 2>&1; then
    result="ok"
  else
    result="FINDING (see $log)"
    status=1
    # CI's clone is gone after the run: the report and the reproducer go to stderr too.
    { echo "---- fuzz $t: report ----"; grep -av '^#[0-9]* *\(NEW\|REDUCE\|pulse\|INITED\|READ\)' "$log" | tail -n 60
      for a in build-fuzz/findings/"$t"/crash-* build-fuzz/findings/"$t"/leak-* build-fuzz/findings/"$t"/timeout-* build-fuzz/findings/"$t"/oom-*; do
        [ -f "$a" ] || continue
        echo "---- reproducer $a (base64; decode into tests/fuzz/regressions/$t/) ----"; base64 -w 120 "$a" | head -c 40000; echo
      done; } >&2
  fi
  execs=$(grep -ao 'stat::number_of_executed_units: *[0-9]*' "$log" | tail -n 1 | grep -o '[0-9]*$' || echo "?")
  summary+=("$(printf '%-10s %12s execs in %ss  %s' "$t" "$execs" "$SECS" "$result")")
  echo "fuzz: ${summary[-1]}" >&2
done
printf '%s\n' "${summary[@]}" > build-fuzz/summary.txt
exit $status
