#!/usr/bin/env bash
# Create ./.venv (if missing) and install the project with its dev, loggers and examples extras.
# torch is installed first as the 2.13.0 CPU wheel so that no CUDA build is downloaded.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
if ! .venv/bin/python -c "import torch" 2>/dev/null; then
    # the CPU build by its local version (a wheel beside the registry, as on the project's
    # machines), else from PyTorch's CPU index (PyPI's torch 2.13.0 is the CUDA build)
    .venv/bin/python -m pip install -q "torch==2.13.0+cpu" 2>/dev/null \
        || .venv/bin/python -m pip install -q "torch==2.13.0" \
            --index-url https://download.pytorch.org/whl/cpu
fi
.venv/bin/python -m pip install -q -e ".[dev,loggers,examples,mujoco,distributed,docs]"
# Hydra's Ray launcher (hydra/launcher=ray) without its cloudpickle<3 pin, which joblib 1.6 of
# the dev extra contradicts; its local launcher does not import cloudpickle (docs/scaling.md).
.venv/bin/python -m pip install -q --no-deps "hydra-ray-launcher==1.2.2"
# Offscreen rendering (README picture) needs an EGL or OSMesa library; install one when root.
if ! ldconfig -p 2>/dev/null | grep -q -E "libEGL.so.1|libOSMesa"; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        (apt-get update -qq && apt-get install -y -qq libegl1 libosmesa6) >/dev/null 2>&1 \
            || echo "setup: could not install EGL/OSMesa; rendering will be unavailable" >&2
    fi
fi
