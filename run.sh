#!/usr/bin/env bash
# One entry point for a fresh Debian/Ubuntu machine: installs what is missing, then
#   ./run.sh demo   the benchmark's quick profile: generates its dataset, trains and scores RAM Net and the baselines
#   ./run.sh test   runs the test suite (what CI runs, through .ci/run)
set -euo pipefail
cd "$(dirname "$0")"
VENV=.venv
PY=${PYTHON:-python3}

ensure_system() {
  # Off-screen OpenGL through Mesa (EGL + llvmpipe; OSMesa as the fallback), and ffmpeg-free video through OpenCV.
  local pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6)
  local missing=()
  for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
  if ((${#missing[@]})); then
    local sudo=""; [ "$(id -u)" = 0 ] || sudo=sudo
    echo "installing system packages: ${missing[*]}"
    $sudo apt-get update -qq && $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
}

ensure_python() {
  local stamp=$VENV/.installed
  if [ -f "$stamp" ] && [ "$stamp" -nt pyproject.toml ]; then return; fi
  [ -x $VENV/bin/python ] || $PY -m venv $VENV
  local torch_src=()
  # torch==2.13.0 for the CPU: from a local wheel where the machine has one, else from PyTorch's CPU index
  # (PyPI's default Linux wheel is a multi-GB CUDA build).
  ls "${PIP_FIND_LINKS:-/nonexistent}"/torch-2.13.0* >/dev/null 2>&1 || torch_src=(--extra-index-url https://download.pytorch.org/whl/cpu)
  $VENV/bin/pip install -q "${torch_src[@]}" torch==2.13.0
  $VENV/bin/pip install -q -e ".[test]"
  touch "$stamp"
}

cmd=${1:-demo}
shift || true
ensure_system
ensure_python
case "$cmd" in
  demo)
    # The benchmark's TensorBoard logs need tensorboard (optional: without it the losses go to history.jsonl only).
    $VENV/bin/python -c "import tensorboard" 2>/dev/null || $VENV/bin/pip install -q -e ".[benchmark]" || true
    # The paper's experiment, quick profile: generates benchmark-data/quick (render + convert), trains the five
    # models, scores them, writes runs/quick/results.md (under 60 min on a 2-core CPU; README, "Benchmark").
    $VENV/bin/benchmark run --profile quick "$@"
    ;;
  test)
    # The Ray executor's tests (tests/test_tools_ray.py) need the optional extra; about 10 s from a wheel cache.
    $VENV/bin/python -c "import ray" 2>/dev/null || $VENV/bin/pip install -q "ray[default]==2.60.0"
    $VENV/bin/python -m pytest -q "$@"
    ;;
  *)
    echo "usage: ./run.sh demo|test" >&2; exit 2 ;;
esac
