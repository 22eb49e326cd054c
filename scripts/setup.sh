#!/usr/bin/env bash
# Installs what rvloss needs on Debian/Ubuntu when it is missing: the compiler tool chain,
# Eigen, nanoflann, doctest, Google Benchmark (Debian packages) and a Python venv (build/venv)
# with everything the Python package, its tests and the parity tests need.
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

# Python: Debian's python3 with a venv under build/ (never pip into the system Python). The venv
# sees Debian's site packages (--system-site-packages): numpy 1.24, torch 1.13 (built against
# numpy 1.x, so pip must never upgrade numpy: every pip call below is constrained to Debian's
# numpy) and h5py. Into the venv from PyPI: the package's build tools (scikit-build-core,
# nanobind), the test packages (pytest, scipy, hdbscan, scikit-learn, ruff) and the official AV2
# evaluator (bucketed-scene-flow-eval, with open3d and the few modules its import needs).
# RVLOSS_SETUP_PYTHON=0 (demo.sh) skips all of it; RVLOSS_SETUP_OFFICIAL_EVAL=0 skips the
# evaluator (about 450 MB). Each import promised here is checked at the end.
[ "${RVLOSS_SETUP_PYTHON:-1}" = 1 ] || exit 0
root=$(cd "$(dirname "$0")/.." && pwd)
venv=${RVLOSS_VENV:-$root/build/venv}
py_packages=(python3-dev python3-venv python3-numpy python3-torch python3-h5py)
if [ "${RVLOSS_SETUP_OFFICIAL_EVAL:-1}" = 1 ]; then
  py_packages+=(libegl1 libgl1 libusb-1.0-0)  # shared libraries open3d loads
fi
missing=()
for p in "${py_packages[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi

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
# parity_metrics_official). Its evaluation code cannot be imported without open3d
# (bucketed_scene_flow_eval/datastructures/__init__.py imports open3d, cv2 and pyquaternion),
# whose own requirements are heavy and unneeded: open3d and the evaluator go in with --no-deps,
# after the light modules their imports need, so that no later resolver run sees them.
official="import bucketed_scene_flow_eval.eval, bucketed_scene_flow_eval.datasets"
if [ "${RVLOSS_SETUP_OFFICIAL_EVAL:-1}" = 1 ] && ! "$vpy" -c "$official" 2>/dev/null; then
  echo "setup: installing bucketed-scene-flow-eval (official AV2 evaluator) and open3d into $venv"
  pip_install pyquaternion pandas tqdm opencv-python-headless plotly dash janus
  pip_install --no-deps bucketed-scene-flow-eval==2.0.25 open3d==0.20.0
fi

# --- whole-dataset tools (docs/datasets.md): Ray, for `rvloss ... --ray` and its tests
# (python/tests/test_datasets_ray.py run it on a local Ray cluster); h5py is Debian's above.
if ! "$vpy" -c "import ray" 2>/dev/null; then
  echo "setup: installing ray into $venv"
  pip_install "ray>=2.10"
fi
"$vpy" -c "import ray" 2>/dev/null || {
  echo "setup: FAILED, ray cannot be imported in $venv" >&2
  exit 1
}
# --- end of the whole-dataset tools' block

checks=(numpy scipy hdbscan sklearn pytest scikit_build_core nanobind torch h5py)
[ "${RVLOSS_SETUP_OFFICIAL_EVAL:-1}" = 1 ] && checks+=("$official")
failed=()
for c in "${checks[@]}"; do
  case $c in import*) stmt=$c ;; *) stmt="import $c" ;; esac
  "$vpy" -c "$stmt" 2>/dev/null || failed+=("$stmt")
done
"$vpy" -c "import numpy, sys; sys.exit(int(numpy.__version__.split('.')[0]) >= 2)" ||
  failed+=("numpy < 2 (Debian's torch is built against numpy 1.x)")
"$vpy" -m ruff --version >/dev/null 2>&1 || failed+=("ruff")
if [ "${#failed[@]}" -gt 0 ]; then
  echo "setup: FAILED, missing in $venv after installing:" >&2
  for f in "${failed[@]}"; do
    echo "  $f" >&2
    "$vpy" -c "$(case $f in import*) echo "$f" ;; *) echo "import ${f%% *}" ;; esac)" 2>&1 |
      tail -1 | sed 's/^/    /' >&2 || true
  done
  exit 1
fi
