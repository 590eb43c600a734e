#!/usr/bin/env bash
# Installs the official DreamerV3 1.5.0 (PyPI) with a mid-2023 JAX stack into its own
# virtual environment outside the repository, for bench/peer.py.
#
#   bash bench/peer_setup.sh            # venv at ~/.cache/mjx_dreamer_peer/venv
#   PEER_VENV=/some/dir bash bench/peer_setup.sh
#
# dreamerv3 1.5.0 lists unpinned jax / jaxlib / optax / tensorflow-cpu /
# tensorflow_probability and gym==0.19.0; the pins below are releases of June-August
# 2023 that install together on Python 3.11 (chex 0.1.8x needs numpy >= 1.25, which
# tensorflow-cpu 2.13 refuses; indirect dependencies are pinned to 2023 releases too). It is installed with --no-deps so pip does
# not pull today's jax; gym 0.19.0's metadata no longer installs with current pip
# (and gym is only used by the package's gym env wrapper, not by the agent or dmc).
set -euo pipefail
VENV=${PEER_VENV:-$HOME/.cache/mjx_dreamer_peer/venv}
PY=${PEER_PYTHON:-python3.11}
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
P="$VENV/bin/python"
"$P" -m pip install -q --upgrade "pip<24.1" "setuptools<70" wheel
"$P" -m pip install -q \
  "jax==0.4.13" "jaxlib==0.4.13" "numpy==1.24.3" "scipy==1.11.1" \
  "optax==0.1.7" "chex==0.1.7" "tensorflow-probability==0.21.0" \
  "tensorflow-cpu==2.13.0" "ruamel.yaml==0.17.32" "cloudpickle==2.2.1" "rich==13.4.2" \
  "dm-control==1.0.14" "mujoco==2.3.7" \
  "ml-dtypes==0.2.0" "dm-tree==0.1.8" "wrapt==1.15.0" "absl-py==1.4.0" "protobuf==4.23.4"
"$P" -m pip install -q --no-deps "dreamerv3==1.5.0"
"$P" - <<'PY'
import jax, jaxlib, optax, tensorflow_probability as tfp, dm_control, mujoco
import importlib.metadata as md
print("jax", jax.__version__, "jaxlib", jaxlib.__version__, "optax", optax.__version__,
      "tfp", tfp.__version__, "mujoco", mujoco.__version__, "dreamerv3", md.version("dreamerv3"))
import dreamerv3  # noqa: F401
PY
echo "peer venv: $VENV"
