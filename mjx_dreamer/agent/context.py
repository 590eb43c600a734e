"""Every difference between the four context modes (docs/method.md 8.1), in one place.

``default`` and ``hidden`` agents have the same networks (the default-context method is
a hidden agent trained at the default context only); ``concat`` appends the context to
the encoder's input and reconstructs it; ``crssm`` feeds it to the GRU input and to
every head, actor and critic.

jax is imported inside the functions that build arrays, so that the command-line checks
read the names (MODES, READS_CONTEXT, method) before jax starts.
"""

from __future__ import annotations

import typing

from mjx_dreamer.config import Config, ModelConfig

if typing.TYPE_CHECKING:
    from jax import Array
MODES = typing.get_args(typing.get_type_hints(Config)["mode"])  # config's mode= choices
READS_CONTEXT = ("concat", "crssm")  # the modes whose networks read the context


def method(mode: str, setting: str) -> str:
    """The method an agent's scores count as: a hidden-context agent trained at the
    default context only is the default-context method (same networks, same data)."""
    return "default" if mode == "hidden" and setting == "default" else mode


def encoder_inputs(
    obs: Array, image: Array, context: Array, mode: str, pixels: bool
) -> tuple[Array | None, Array | None]:
    """-> (vector input [..., V] or None, image [..., 64, 64, 3] or None) of the encoder."""
    import jax.numpy as jnp

    if pixels:  # concat: CNN(image) || MLP(symlog c)
        return (context if mode == "concat" else None), image
    if mode == "concat":  # one MLP on symlog([obs; c])
        return jnp.concatenate([obs, context], -1), None
    return obs, None


def dynamics_inputs(stoch: Array, action: Array, context: Array, mode: str) -> Array:
    """GRU input before img_in: [flat z; a] (+ c in crssm) -> [..., S*K + A (+ C)]."""
    import jax.numpy as jnp

    parts = [stoch.reshape(stoch.shape[:-2] + (-1,)), action]
    if mode == "crssm":
        parts.append(context)
    return jnp.concatenate(parts, -1)


def head_features(deter: Array, stoch: Array, context: Array, mode: str) -> Array:
    """Head/actor/critic input s = [h; flat z] (+ c in crssm) -> [..., feature_dim]."""
    import jax.numpy as jnp

    parts = [deter, stoch.reshape(stoch.shape[:-2] + (-1,))]
    if mode == "crssm":
        parts.append(context)
    return jnp.concatenate(parts, -1)


def feature_dim(m: ModelConfig, mode: str, context_dim: int) -> int:
    """Width of head_features: D + S*K (+ C in crssm)."""
    return m.deter + m.stoch * m.classes + (context_dim if mode == "crssm" else 0)


def decoder_targets(
    obs: Array, image: Array, context: Array, mode: str, pixels: bool
) -> dict[str, Array]:
    """Reconstruction targets by key: obs or image, plus the context in concat mode."""
    targets = {"image": image} if pixels else {"obs": obs}
    if mode == "concat":
        targets["context"] = context
    return targets


def observed_targets(
    obs: Array, image: Array, context: Array, mode: str, pixels: bool
) -> dict[str, Array]:
    """decoder_targets without concat's context: what an episode observes (the
    likelihood that context inference scores)."""
    targets = decoder_targets(obs, image, context, mode, pixels)
    targets.pop("context", None)
    return targets
