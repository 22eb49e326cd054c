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

# The official AV2 scene flow evaluator, for tests/parity/metrics_parity.py (ctest
# parity_metrics_official, which SKIPs without it). Opt-in: its evaluation code cannot be
# imported without open3d (bucketed_scene_flow_eval/datastructures/__init__.py imports open3d,
# cv2 and pyquaternion), so `pip install --no-deps` plus light packages is not enough. This
# installs open3d without its own dependencies (400 MB wheel, about 20 s) plus the few modules
# its import needs (plotly, dash, janus; libusb), opencv-python-headless, pandas, tqdm.
# On by default with the Python packages (RVLOSS_SETUP_OFFICIAL_EVAL=0 turns it off); a failure
# here is not fatal, the parity test then reports SKIP.
if [ "${RVLOSS_SETUP_PYTHON:-1}" = 1 ] && [ "${RVLOSS_SETUP_OFFICIAL_EVAL:-1}" = 1 ] &&
  ! python3 -c \
  "import bucketed_scene_flow_eval.eval, bucketed_scene_flow_eval.datasets" 2>/dev/null; then
  echo "setup: installing bucketed-scene-flow-eval (official AV2 evaluator) and open3d"
  (
    dpkg -s libusb-1.0-0 >/dev/null 2>&1 || {
      as_root apt-get update -qq
      as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
    }
    pip_eval() {
      python3 -m pip install --quiet "$@" 2>/dev/null ||
        python3 -m pip install --quiet --break-system-packages "$@"
    }
    pip_eval --no-deps bucketed-scene-flow-eval==2.0.25 open3d==0.20.0
    pip_eval pyquaternion pandas tqdm opencv-python-headless plotly dash janus
  ) || echo "setup: could not install the official evaluator; parity_metrics_official will SKIP"
fi
