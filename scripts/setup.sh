#!/usr/bin/env bash
# Installs what rvloss needs on Debian/Ubuntu when it is missing: the compiler tool chain,
# Eigen, nanoflann (the loss), stb and CLI11 (the tools' PNG writer, the examples' command
# lines), doctest, Google Benchmark (Debian packages) and a Python venv (build/venv)
# with everything the Python package, its tests and the parity tests need.
# Run by demo.sh and test.sh; safe to run again.
set -euo pipefail

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }
apt_missing() {  # apt_missing PACKAGE...: installs those that dpkg does not know
  local p missing=()
  for p in "$@"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
  done
  [ "${#missing[@]}" -gt 0 ] || return 0
  echo "setup: installing ${missing[*]}"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
}

apt_missing cmake g++ make libeigen3-dev libnanoflann-dev libstb-dev libcli11-dev doctest-dev \
  libbenchmark-dev python3

# Python: Debian's python3 with a venv under build/ (never pip into the system Python). The venv
# sees Debian's site packages (--system-site-packages): numpy 1.24, torch 1.13 (built against
# numpy 1.x, so pip must never upgrade numpy: every pip call below is constrained to Debian's
# numpy) and h5py. Into the venv from PyPI: the package's build tools (scikit-build-core,
# nanobind) and the test packages (pytest, scipy, hdbscan, scikit-learn, ruff); the official AV2
# evaluator goes into a second venv (below). RVLOSS_SETUP_PYTHON=0 (demo.sh) skips all of it;
# RVLOSS_SETUP_OFFICIAL_EVAL=0 skips the evaluator (about 1 GB installed). Each import promised
# here is checked at the end.
[ "${RVLOSS_SETUP_PYTHON:-1}" = 1 ] || exit 0
root=$(cd "$(dirname "$0")/.." && pwd)
venv=${RVLOSS_VENV:-$root/build/venv}
py_packages=(python3-dev python3-venv python3-numpy python3-torch python3-h5py
             python3-matplotlib  # the curves of examples/torch/run_all.py
             clang-format)  # clang-format: the format check of scripts/test.sh
if [ "${RVLOSS_SETUP_OFFICIAL_EVAL:-1}" = 1 ]; then
  py_packages+=(libegl1 libgl1 libusb-1.0-0)  # shared libraries open3d loads
fi
apt_missing "${py_packages[@]}"

if ! "$venv/bin/python" -c "import sys" 2>/dev/null; then
  echo "setup: creating the venv $venv"
  rm -rf "$venv"
  mkdir -p "$(dirname "$venv")"
  /usr/bin/python3 -m venv --system-site-packages "$venv"
fi
vpy="$venv/bin/python"
constraints="$venv/rvloss-constraints.txt"
"$vpy" -c "import numpy; print('numpy==' + numpy.__version__)" >"$constraints"
pip_install() {
  "$vpy" -m pip install --quiet --disable-pip-version-check --no-warn-script-location \
    --constraint "$constraints" "$@"
}

if ! "$vpy" -c "import scikit_build_core, nanobind, pytest, scipy, hdbscan, sklearn" 2>/dev/null ||
  ! "$vpy" -m ruff --version >/dev/null 2>&1; then
  echo "setup: installing scikit-build-core, nanobind, pytest, scipy, hdbscan, scikit-learn and ruff into $venv"
  pip_install "scikit-build-core>=0.10" "nanobind>=2.4" pytest scipy hdbscan scikit-learn ruff
fi

# The official AV2 scene flow evaluator, for tests/parity/metrics_parity.py (ctest
# parity_metrics_official), in a venv of its own, build/venv-eval: it runs with numpy 2, whose
# promotion rules (float32 speeds compared with float64 bucket edges in double) define its
# results on the bucket edges (docs/metrics.md), while build/venv keeps Debian's numpy 1.24 for
# torch. Its evaluation code cannot be imported without open3d
# (bucketed_scene_flow_eval/datastructures/__init__.py imports open3d, cv2 and pyquaternion),
# whose own requirements are heavy and unneeded: open3d and the evaluator go in with --no-deps,
# after the light modules their imports need, so that no later resolver run sees them.
eval_venv=${RVLOSS_EVAL_VENV:-$root/build/venv-eval}
eval_py="$eval_venv/bin/python"
official="import bucketed_scene_flow_eval.eval, bucketed_scene_flow_eval.datasets"
if [ "${RVLOSS_SETUP_OFFICIAL_EVAL:-1}" = 1 ] && ! "$eval_py" -c "$official" 2>/dev/null; then
  echo "setup: installing bucketed-scene-flow-eval (official AV2 evaluator) and open3d into $eval_venv"
  "$eval_py" -c "import sys" 2>/dev/null || /usr/bin/python3 -m venv "$eval_venv"
  eval_pip() {
    "$eval_py" -m pip install --quiet --disable-pip-version-check --no-warn-script-location "$@"
  }
  eval_pip "numpy>=2" scipy pyquaternion pandas tqdm opencv-python-headless plotly dash janus
  eval_pip --no-deps bucketed-scene-flow-eval==2.0.25 open3d==0.20.0
fi

# --- whole-dataset tools (docs/datasets.md): Ray, for `rvloss ... --ray` and its tests
# (python/tests/test_datasets_ray.py run it on a local Ray cluster); h5py is Debian's above.
# The versions the tests were run with: 2.44.1 (before token authentication) to 2.61.0 (token
# authentication on by default); a Ray outside the range is replaced.
ray_range=">=2.44,<2.62"
if ! "$vpy" -c "
import sys, ray
v = tuple(int(x) for x in ray.__version__.split('.')[:2])
sys.exit(not ((2, 44) <= v < (2, 62)))" 2>/dev/null; then
  echo "setup: installing ray$ray_range into $venv"
  pip_install "ray$ray_range"
fi
"$vpy" -c "import ray" 2>/dev/null || {
  echo "setup: FAILED, ray cannot be imported in $venv" >&2
  exit 1
}
# --- end of the whole-dataset tools' block

# Every import promised above, checked: a missing one fails here, loudly, not as a skip later.
failed=0
check() {  # check PYTHON STATEMENT
  local why
  if ! why=$("$1" -c "$2" 2>&1 >/dev/null); then
    echo "setup: FAILED with $1: $2: ${why##*$'\n'}" >&2
    failed=1
  fi
}
check "$vpy" "import numpy, sys; sys.exit(int(numpy.__version__.split('.')[0]) >= 2 and 'numpy ' + numpy.__version__ + ' >= 2 (torch 1.13 needs numpy 1.x)')"
for m in scipy hdbscan sklearn pytest scikit_build_core nanobind torch h5py matplotlib ruff; do
  check "$vpy" "import $m"
done
if [ "${RVLOSS_SETUP_OFFICIAL_EVAL:-1}" = 1 ]; then
  check "$eval_py" "$official"
  check "$eval_py" "import numpy, sys; sys.exit(int(numpy.__version__.split('.')[0]) < 2 and 'numpy ' + numpy.__version__ + ' < 2')"
fi
[ "$failed" = 0 ] || exit 1
