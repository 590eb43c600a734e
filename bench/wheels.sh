#!/usr/bin/env bash
# Download into .whl/ the Python 3.12 wheels an offline GPU host needs (its image has JAX, flax,
# optax, chex, numpy, scipy, etils, absl-py, protobuf; not MuJoCo or tensorboardX).
# usage: bash bench/wheels.sh   (then copy .whl/ with the checkout and run bench/gpu_session.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || { mkdir -p .git/info; echo /.whl/ >>.git/info/exclude; }
plat=""
for p in manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64 \
  manylinux1_x86_64; do plat="$plat --platform $p"; done
# --no-deps: each needed dependency that the image lacks is named here, one version each.
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  $plat -d .whl mujoco==4.0.1 mujoco-core==4.0.1 mujoco-studio==4.0.1 mujoco-studio-wasm==4.0.1 \
  mujoco-mjx==3.17.0 glfw pyopengl trimesh websockets tensorboardX
du -sh .whl
