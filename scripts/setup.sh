#!/usr/bin/env bash
# Installs the Debian 12 packages opmloc needs (only those missing) and configures +
# builds the project in ./build. Usage: scripts/setup.sh [extra cmake args]
set -euo pipefail
cd "$(dirname "$0")/.."

PKGS=(build-essential cmake pkg-config libeigen3-dev libceres-dev libcli11-dev
      nlohmann-json3-dev libgtest-dev googletest libbenchmark-dev pybind11-dev
      python3-dev python3-numpy python3-scipy python3-mne chromium libgoogle-glog-dev
      libblas-dev liblapack-dev libopenblas0-serial libopenblas0-pthread libmatio-dev octave
      clang-14 libclang-rt-14-dev python3-pip python3-setuptools python3-wheel python3-tqdm ccache)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "[setup] installing: ${missing[*]}" >&2
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
fi

# ccache (installed above): rebuilds of the same sources, in any clone, are cache hits.
source scripts/ccache_env.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release $OPMLOC_LAUNCHER "$@" >/dev/null
cmake --build build -j"${OPMLOC_JOBS:-2}"
