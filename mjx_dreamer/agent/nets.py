"""Network building blocks: Dense-LN-SiLU MLPs, conv encoder, image decoder, init helpers.

Every hidden layer is matmul -> LayerNorm (eps 1e-3, f32) -> SiLU with no bias before the
norm; output layers are affine with a uniform ``outscale`` init (docs/method.md 3.1).
``dtype`` is the compute dtype of matmuls/convs; params, LayerNorm and outputs stay f32.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array
LN_EPS = 1e-3  # DreamerV3's LayerNorm eps, not flax's 1e-6
TRUNC_STD = 0.87962566103423978  # std of a unit normal truncated to +-2


def symlog(x: Array) -> Array:
    """sign(x) log(1 + |x|), elementwise."""
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


def symexp(x: Array) -> Array:
    """sign(x) (exp(|x|) - 1), the inverse of symlog."""
    return jnp.sign(x) * jnp.expm1(jnp.abs(x))


def _fans(shape: Sequence[int]) -> tuple[float, float]:
    """(fan_in, fan_out) with the kernel's leading axes as the receptive field."""
    receptive = math.prod(shape[:-2]) if len(shape) > 2 else 1
    return shape[-2] * receptive, shape[-1] * receptive


def hidden_init(fan_avg: float | None = None):
    """Truncated normal (+-2 sigma) with variance 1/fan_avg (docs/method.md 3.1)."""

    def init(key, shape, dtype=jnp.float32):
        fan = fan_avg if fan_avg is not None else sum(_fans(shape)) / 2
        std = math.sqrt(1.0 / fan) / TRUNC_STD
        return std * jax.random.truncated_normal(key, -2.0, 2.0, shape, dtype)

    return init


def output_init(outscale: float, fan_avg: float | None = None):
    """Uniform(-L, L), L = sqrt(3 outscale / fan_avg); outscale 0 gives exact zeros."""

    def init(key, shape, dtype=jnp.float32):
        if outscale == 0.0:
            return jnp.zeros(shape, dtype)
        fan = fan_avg if fan_avg is not None else sum(_fans(shape)) / 2
        limit = math.sqrt(3.0 * outscale / fan)
        return jax.random.uniform(key, shape, dtype, -limit, limit)

    return init


def layer_norm(x: Array, name: str | None = None) -> Array:
    """LayerNorm over the last axis in float32 (inside a compact module)."""
    return nn.LayerNorm(epsilon=LN_EPS, dtype=jnp.float32, name=name)(
        x.astype(jnp.float32)
    )


def layer_norm_apply(params: Any, x: Array) -> Array:
    """layer_norm as a pure function of its parameters {scale, bias} [..., N] -> [..., N]."""
    # parent=None: usable inside another module's method without becoming a submodule.
    ln = nn.LayerNorm(epsilon=LN_EPS, dtype=jnp.float32, parent=None)
    return ln.apply({"params": params}, x.astype(jnp.float32))


# (offset, groups G, classes K): input columns offset .. offset + G K of a layer are the
# flat one-hot latent z [G, K] (every group one-hot or all zero), as in [h; z; c].
OneHotBlock = tuple[int, int, int]


def _dense(x: Array, kernel: Array, dtype: Any) -> Array:
    """x [..., F] @ kernel [F, U] in dtype, as flax's Dense without a bias."""
    return jnp.dot(x.astype(dtype), kernel.astype(dtype))


def _onehot_rows(z: Array, groups: int, classes: int) -> Array:
    """Table row of each group of flat one-hot z [..., G K] -> int32 [..., G].

    Group g's row is g (K + 1) + its class, or g (K + 1) + K (the zero row) for an
    all-zero group: sum_k z_gk (k - K) + K, as one product with a [G K, G] matrix
    (a reduction over 32 classes is several times slower on a CPU than this matmul;
    docs/benchmarks.md, section 9.4). A straight-through sample's hot entry,
    sg(s) + p - sg(p), can be 1 -+ 1 ulp, and its other entries are exactly 0: round,
    not truncate.
    """
    k = np.arange(groups * classes)
    coef = np.zeros((groups * classes, groups), np.float32)
    coef[k, k // classes] = k % classes - classes
    cls = jnp.dot(z.astype(jnp.float32), coef, precision=jax.lax.Precision.HIGHEST)
    row = jnp.round(cls + classes).astype(jnp.int32)
    return row + (classes + 1) * jnp.arange(groups, dtype=jnp.int32)


def _onehot_forward(x: Array, kernel: Array, block: OneHotBlock, dtype: Any) -> Array:
    """x @ kernel with the one-hot block's product as G row gathers instead of a matmul.

    z W_z of one-hot z is the sum of one kernel row per group: G row reads instead of a
    G K-deep product (on a CPU about 4x faster for that part; docs/benchmarks.md,
    section 9.3). An all-zero group reads an appended zero row. Equal to the matmul up
    to the order of the sum.
    """
    off, groups, classes = block
    end = off + groups * classes
    row = _onehot_rows(x[..., off:end], groups, classes)
    kz = kernel[off:end].astype(dtype).reshape(groups, classes, -1)
    table = jnp.concatenate([kz, jnp.zeros_like(kz[:, :1])], 1)
    table = table.reshape(groups * (classes + 1), -1)
    y = _dense(x[..., :off], kernel[:off], dtype) if off else 0.0
    for g in range(groups):
        y = y + jnp.take(table, row[..., g], axis=0, mode="clip")
    rest, kr = x[..., end:].astype(dtype), kernel[end:].astype(dtype)
    if rest.shape[-1] > 8:
        return y + jnp.dot(rest, kr)
    for j in range(rest.shape[-1]):  # a few context / action inputs: multiply-adds
        y = y + rest[..., j : j + 1] * kr[j]
    return y


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def onehot_dense(x: Array, kernel: Array, block: OneHotBlock, dtype: Any) -> Array:
    """x [..., F] @ kernel [F, U] -> [..., U] for x holding a one-hot block (see above).

    The forward pass gathers; the backward pass is the matmul's own (the same dx and
    dkernel as flax's Dense).
    """
    return _onehot_forward(x, kernel, block, dtype)


def _onehot_fwd(x, kernel, block, dtype):
    return _onehot_forward(x, kernel, block, dtype), (x, kernel)


def _onehot_bwd(block, dtype, res, ct):
    x, kernel = res
    return jax.vjp(lambda x, k: _dense(x, k, dtype), x, kernel)[1](ct)


onehot_dense.defvjp(_onehot_fwd, _onehot_bwd)


def onehot_gather(setting: str, compute_dtype: str) -> bool:
    """Whether first layers gather their one-hot rows (model.onehot_gather)."""
    if setting == "auto":
        return compute_dtype == "float32" and jax.default_backend() == "cpu"
    return setting == "on"


class OneHotDense(nn.Module):
    """flax's Dense without bias (same parameter, same init) over an input with a
    one-hot block, multiplied by onehot_dense."""

    units: int
    block: OneHotBlock
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: Array) -> Array:
        shape = (x.shape[-1], self.units)
        kernel = self.param("kernel", hidden_init(), shape, jnp.float32)
        return onehot_dense(x, kernel, self.block, self.dtype)


class DenseLN(nn.Module):
    """One hidden layer: x W (no bias) -> LayerNorm -> SiLU.

    With ``onehot``, x holds a one-hot block whose product is gathered (OneHotDense;
    the parameter is the same "Dense_0/kernel").
    """

    units: int
    dtype: Any = jnp.float32
    onehot: OneHotBlock | None = None

    @nn.compact
    def __call__(self, x: Array) -> Array:
        if self.onehot is None:
            dense = nn.Dense(
                self.units, use_bias=False, kernel_init=hidden_init(), dtype=self.dtype
            )
        else:
            dense = OneHotDense(self.units, self.onehot, self.dtype, name="Dense_0")
        return jax.nn.silu(layer_norm(dense(x)))


class Linear(nn.Module):
    """Output layer x W + b with uniform outscale init; result in float32."""

    units: int
    outscale: float = 1.0
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: Array) -> Array:
        x = nn.Dense(
            self.units,
            kernel_init=output_init(self.outscale),
            bias_init=nn.initializers.zeros,
            dtype=self.dtype,
        )(x)
        return x.astype(jnp.float32)


class MLP(nn.Module):
    """``layers`` x DenseLN(``units``); the last hidden layer is the output (no head).

    ``onehot``: the one-hot block of the input, for the first layer (DenseLN).
    """

    layers: int
    units: int
    dtype: Any = jnp.float32
    onehot: OneHotBlock | None = None

    @nn.compact
    def __call__(self, x: Array) -> Array:
        for i in range(self.layers):
            x = DenseLN(self.units, self.dtype, self.onehot if i == 0 else None)(x)
        return x


class ConvEncoder(nn.Module):
    """[..., 64, 64, 3] uint8 -> [..., 16 * 8 * depth]: 4 x (conv k4 s2, LN, SiLU)."""

    depth: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, image: Array) -> Array:
        lead = image.shape[:-3]
        x = image.reshape((-1,) + image.shape[-3:]).astype(jnp.float32) / 255.0 - 0.5
        stages = int(math.log2(image.shape[-2])) - 2  # down to 4 x 4
        for i in range(stages):
            x = nn.Conv(
                self.depth * 2**i,
                (4, 4),
                strides=(2, 2),
                padding="SAME",
                use_bias=False,
                kernel_init=hidden_init(),
                dtype=self.dtype,
            )(x)
            x = jax.nn.silu(layer_norm(x))
        return x.reshape(lead + (-1,))


def depth_to_space(y: Array, n: int) -> Array:
    """Interleave the 4 phase groups of a [B, n+1, n+1, 4, C] conv into [B, 2n, 2n, C].

    Output pixel (2m + py, 2k + px) is phase (py, px) of window (m + py, k + px).
    """
    rows = []
    for py in range(2):
        cols = [y[:, py : py + n, px : px + n, 2 * py + px] for px in range(2)]
        row = jnp.stack(cols, axis=3)  # [B, n, n, 2, C]
        rows.append(row.reshape(row.shape[0], n, 2 * n, row.shape[-1]))
    out = jnp.stack(rows, axis=2)  # [B, n, 2, 2n, C]
    return out.reshape(out.shape[0], 2 * n, 2 * n, out.shape[-1])


class Upsample(nn.Module):
    """Transposed conv k4 s2 'SAME' written as a 2x2 conv + depth-to-space.

    Each output phase of a k4 s2 transposed conv reads a 2x2 input window, so one
    2x2 VALID conv on the 1-padded input with 4 x C outputs (one group per phase)
    spans exactly the same function class with the same parameter count (16 Cin Cout).
    The init uses the transposed conv's fan (k = 4). Flax's ConvTranspose backward is
    about 10x slower on the CPU (measured on 2 cores), which is why it is not used.
    """

    features: int
    outscale: float | None = None  # None: hidden layer (trunc-normal, no bias)
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: Array) -> Array:
        n, cin = x.shape[1], x.shape[-1]
        fan_avg = 16 * (cin + self.features) / 2
        hidden = self.outscale is None
        kinit = hidden_init(fan_avg) if hidden else output_init(self.outscale, fan_avg)
        x = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
        y = nn.Conv(
            4 * self.features,
            (2, 2),
            padding="VALID",
            use_bias=False,
            kernel_init=kinit,
            dtype=self.dtype,
        )(x)
        y = y.reshape(y.shape[:3] + (4, self.features))
        y = depth_to_space(y, n)
        if not hidden:  # one bias per output channel, shared by the 4 phases
            y = y + self.param("bias", nn.initializers.zeros, (self.features,))
        return y


class ImageDecoder(nn.Module):
    """[..., F] -> [..., 64, 64, 3] (mean, no sigmoid): linear -> 4x4x8d -> 4 upsamplings."""

    depth: int
    size: int = 64
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, feat: Array) -> Array:
        lead = feat.shape[:-1]
        stages = int(math.log2(self.size)) - 2  # 4 -> 64: 4 upsamplings
        top = self.depth * 2 ** (stages - 1)
        x = Linear(4 * 4 * top, 1.0, self.dtype)(feat.reshape(-1, feat.shape[-1]))
        x = x.reshape(-1, 4, 4, top)
        for i in reversed(range(stages - 1)):
            x = Upsample(self.depth * 2**i, None, self.dtype)(x)
            x = jax.nn.silu(layer_norm(x))
        x = Upsample(3, 1.0, self.dtype)(x).astype(jnp.float32)
        return x.reshape(lead + x.shape[1:]) + 0.5


class Head(nn.Module):
    """MLP -> Linear(``out``) with ``outscale`` init; [..., F] -> [..., out] f32."""

    layers: int
    units: int
    out: int
    outscale: float
    dtype: Any = jnp.float32
    onehot: OneHotBlock | None = None  # of feat, for the first layer (DenseLN)

    @nn.compact
    def __call__(self, feat: Array) -> Array:
        h = MLP(self.layers, self.units, self.dtype, self.onehot)(feat)
        return Linear(self.out, self.outscale, self.dtype)(h)
