#!/usr/bin/env bash
# Installs what rvloss needs on Debian/Ubuntu when it is missing: the compiler tool chain,
# Eigen, nanoflann, doctest, Google Benchmark (Debian packages) and the Python packages of the
# parity tests.
# Run by demo.sh and test.sh; safe to run again.
set -euo pipefail

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

packages=(cmake g++ make libeigen3-dev libnanoflann-dev doctest-dev libbenchmark-dev python3)
missing=()
for p in "${packages[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# numpy + scipy (the numpy reference) and hdbscan + scikit-learn (HDBSCAN parity), from PyPI.
if [ "${RVLOSS_SETUP_PYTHON:-1}" = 1 ] &&
  ! python3 -c "import numpy, scipy, hdbscan, sklearn" 2>/dev/null; then
  echo "setup: installing numpy, scipy, hdbscan and scikit-learn"
  if ! python3 -m pip --version >/dev/null 2>&1; then
    as_root apt-get update -qq
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-pip >/dev/null
  fi
  pkgs=(numpy scipy hdbscan scikit-learn)
  pip_install() {
    python3 -m pip install --quiet "${pkgs[@]}" 2>/dev/null ||
      python3 -m pip install --quiet --break-system-packages "${pkgs[@]}"
  }
  # Without a wheel for this Python, hdbscan builds from source and needs the headers.
  pip_install || {
    as_root apt-get update -qq
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-dev >/dev/null
    pip_install
  }
fi
