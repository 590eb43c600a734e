"""Contextual planar Walker (dm_control walker-walk) on MJX; contexts: gravity, strength.

The MJCF, envs/xml/walker.xml, is written from dm_control's walker.xml. Semantics
follow dm_control / CARL (docs/method.md 9.2). Deviations: Playground's MJX speed
options (Newton 2 iterations / 5 line-search steps instead of 100 / 50, eulerdamp off)
and float32. Observations and rewards are taken after re-syncing kinematics as
dm_control's legacy step does (see ``_sync``).
"""

from __future__ import annotations

import functools
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs import contexts, import_mjx
from envs.base import Physics, local_device

mjx = import_mjx()
Array = jax.Array

CONTEXTS = contexts.WALKER

N_SUBSTEPS = 10  # control dt 0.025 s = 10 x 0.0025 s physics steps
EPISODE_LENGTH = 1000
STAND_HEIGHT = 1.2
MOVE_SPEED = 1.0
# The 7 bodies in declaration order (the observation's orientation order); each
# body's capsule geom has the body's name.
BODIES = (
    "torso",
    "right_thigh",
    "right_leg",
    "right_foot",
    "left_thigh",
    "left_leg",
    "left_foot",
)
# The six actuated, limited hinges, in actuator order.
LEG_JOINTS = (
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_hip",
    "left_knee",
    "left_ankle",
)
DEFAULT_GEAR = (100.0, 50.0, 20.0, 100.0, 50.0, 20.0)
# dm_control steps with 100 / 50 iterations (tol 1e-8) and eulerdamp on; the returns
# of the fast settings against dm_control's are in docs/benchmarks.md 1.1.
# env.solver: (Newton iterations, line-search iterations, eulerdamp). "fast" is MuJoCo
# Playground's MJX tuning; "dm_control" is the fewest iterations that reproduce
# dm_control's 100 / 50 stepping to float32 level (eulerdamp on), at a cost per step
# measured in docs/benchmarks.md.
SOLVERS = {"fast": (2, 5, False), "dm_control": (10, 20, True)}

# The MJCF holds the default context and env.solver=fast; make_mj_model sets the
# solver, apply_context the context.
XML_PATH = os.path.join(os.path.dirname(__file__), "xml", "walker.xml")


class Ids(NamedTuple):
    """Indices into model / data arrays, looked up by name (static under jit).

    Slices where the named elements are declared consecutively, so the jitted code
    slices exactly as it would with literal ranges.
    """

    torso: int  # body id of the torso (root of the tree)
    bodies: slice  # body ids of BODIES (the observation's orientation order)
    capsules: slice  # geom ids of the 7 capsules of BODIES (the floor is not one)
    limited: slice  # joint ids of the six leg hinges (rootz/rootx/rooty are unlimited)
    rooty_qpos: int  # qpos address of the torso's pitch hinge
    legs_qpos: slice  # qpos addresses of the six leg hinges
    com_vx: int  # sensordata address of torso_subtreelinvel's x component


def _span(ids: list[int], what: str) -> slice:
    """Consecutive ids [K] -> slice(first, last + 1); raises if the MJCF breaks the run."""
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise ValueError(
            f"walker.xml: {what} must be declared consecutively, got {ids}"
        )
    return slice(ids[0], ids[-1] + 1)


def model_ids(m: mujoco.MjModel) -> Ids:
    """Ids of the walker's named bodies, geoms, joints and sensor in model m."""
    legs = [m.joint(n).id for n in LEG_JOINTS]
    return Ids(
        torso=m.body("torso").id,
        bodies=_span([m.body(n).id for n in BODIES], "the bodies"),
        capsules=_span([m.geom(n).id for n in BODIES], "the capsules"),
        limited=_span(legs, "the leg joints"),
        rooty_qpos=int(m.jnt_qposadr[m.joint("rooty").id]),
        legs_qpos=_span([int(m.jnt_qposadr[j]) for j in legs], "the leg qpos"),
        com_vx=int(m.sensor_adr[m.sensor("torso_subtreelinvel").id]),
    )


def make_mj_model(context=None, solver: str = "fast") -> mujoco.MjModel:
    """C MuJoCo model with a physical context [2] (default context if None) applied."""
    if solver not in SOLVERS:
        raise ValueError(f"env.solver={solver!r} is not one of {list(SOLVERS)}")
    it, ls, damp = SOLVERS[solver]
    m = mujoco.MjModel.from_xml_path(XML_PATH)
    m.opt.iterations, m.opt.ls_iterations = it, ls
    eulerdamp = int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    if damp:
        m.opt.disableflags &= ~eulerdamp
    else:
        m.opt.disableflags |= eulerdamp
    if context is not None:
        g, s = CONTEXTS.validate(context).astype(np.float64)
        m.opt.gravity[:] = (0.0, 0.0, -g)
        m.actuator_gear[:, 0] = np.asarray(DEFAULT_GEAR) * s
    return m


@functools.cache
def ids() -> Ids:
    """The Ids of the MJCF, looked up once (they do not depend on solver or context)."""
    return model_ids(make_mj_model())


def make_mjx_model() -> mjx.Model:
    """MJX model of the default context (impl='jax', never warp)."""
    return mjx.put_model(make_mj_model(), impl="jax", device=local_device())


def apply_context(model: mjx.Model, context: Array) -> mjx.Model:
    """Pure: model with gravity (0, 0, -context[0]) and gears DEFAULT_GEAR * context[1]."""
    context = jnp.asarray(context, jnp.float32)
    gravity = jnp.zeros(3, jnp.float32).at[2].set(-context[0])
    gear = (
        jnp.asarray(model.actuator_gear)
        .at[:, 0]
        .set(jnp.asarray(DEFAULT_GEAR, jnp.float32) * context[1])
    )
    # Only these two leaves change, so a vmap over contexts batches nothing else.
    return model.tree_replace({"opt.gravity": gravity, "actuator_gear": gear})


def tolerance(
    x: Array,
    lo: float,
    hi: float,
    margin: float,
    value_at_margin: float = 0.1,
    sigmoid: str = "gaussian",
) -> Array:
    """dm_control rewards.tolerance for margin > 0 (gaussian | linear), elementwise."""
    x = jnp.asarray(x, jnp.float32)
    in_bounds = (lo <= x) & (x <= hi)
    d = jnp.where(x < lo, lo - x, x - hi) / margin
    if sigmoid == "gaussian":
        k = np.sqrt(-2.0 * np.log(value_at_margin))
        value = jnp.exp(-0.5 * (d * k) ** 2)
    elif sigmoid == "linear":
        scaled = d * (1.0 - value_at_margin)
        value = jnp.where(jnp.abs(scaled) < 1.0, 1.0 - scaled, 0.0)
    else:
        raise ValueError(f"unknown sigmoid {sigmoid!r}")
    return jnp.where(in_bounds, 1.0, value)


def walk_terms(height: Array, torso_zz: Array, com_vx: Array) -> dict[str, Array]:
    """dm_control walker-walk reward terms [...], each in [0, 1] (see compose_reward).

    standing: tolerance of torso z >= 1.2; upright: (1 + R_zz) / 2; stand: (3 standing
    + upright) / 4; move: tolerance of COM x-velocity >= 1 (= clip(com_vx, 0, 1)).
    """
    standing = tolerance(height, STAND_HEIGHT, np.inf, STAND_HEIGHT / 2)
    upright = (1.0 + torso_zz) / 2.0
    stand = (3.0 * standing + upright) / 4.0
    move = tolerance(com_vx, MOVE_SPEED, np.inf, MOVE_SPEED / 2, 0.5, sigmoid="linear")
    return {"standing": standing, "upright": upright, "stand": stand, "move": move}


def compose_reward(terms: dict[str, Array]) -> Array:
    """walk_terms -> walker-walk reward [...] = stand * (5 move + 1) / 6."""
    return terms["stand"] * (5.0 * terms["move"] + 1.0) / 6.0


def walk_reward(height: Array, torso_zz: Array, com_vx: Array) -> Array:
    """dm_control walker-walk reward [...] from torso z, torso R_zz and COM x-velocity."""
    return compose_reward(walk_terms(height, torso_zz, com_vx))


def observe(data: mjx.Data) -> Array:
    """24-dim dm_control observation [24]: (R_xx, R_xz) of 7 bodies, torso z, qvel."""
    i = ids()
    xmat = data.xmat[i.bodies]
    orientations = jnp.stack([xmat[:, 0, 0], xmat[:, 0, 2]], axis=-1).reshape(14)
    height = data.xpos[i.torso, 2:3]
    return jnp.concatenate([orientations, height, data.qvel]).astype(jnp.float32)


def _reward_inputs(data: mjx.Data) -> tuple[Array, Array, Array]:
    # Torso z, torso R_zz and the COM x-velocity sensor of a synced state (see _sync).
    i = ids()
    return data.xpos[i.torso, 2], data.xmat[i.torso, 2, 2], data.sensordata[i.com_vx]


def reward(data: mjx.Data) -> Array:
    """Walk reward [] of a synced state (see _sync); COM velocity from the sensor."""
    return walk_reward(*_reward_inputs(data))


def reward_terms(data: mjx.Data) -> dict[str, Array]:
    """walk_terms {standing, upright, stand, move} [] of a synced state (see reward)."""
    return walk_terms(*_reward_inputs(data))


def _sync(model: mjx.Model, data: mjx.Data) -> mjx.Data:
    # mjx.step leaves xpos/xmat/sensors at the pre-integration state. dm_control's
    # legacy step ends with mj_step1, so observations and rewards see the state
    # after the last substep: recompute kinematics and velocity sensors (cheap, no
    # collision or solver; the next mjx.step redoes the full forward anyway).
    data = mjx.kinematics(model, data)
    data = mjx.com_pos(model, data)
    data = mjx.com_vel(model, data)
    return mjx.sensor_vel(model, data)


def capsule_segments(data: mjx.Data, half_lengths: Array) -> tuple[Array, Array]:
    """World x-z end points (seg_a [7, 2], seg_b [7, 2]) of the 7 walker capsules."""
    pos = data.geom_xpos[ids().capsules]
    axis = data.geom_xmat[ids().capsules, :, 2]  # capsule axis = geom-frame z
    a = pos - half_lengths[:, None] * axis
    b = pos + half_lengths[:, None] * axis
    return a[:, (0, 2)], b[:, (0, 2)]


def make_physics(solver: str = "fast") -> Physics:
    """Physics record of the contextual Walker (obs [24], action [6] in [-1, 1])."""
    mj_model = make_mj_model(solver=solver)
    model = mjx.put_model(mj_model, impl="jax", device=local_device())
    data0 = mjx.make_data(model, impl="jax", device=local_device())
    i = ids()
    lo = jnp.asarray(mj_model.jnt_range[i.limited, 0], jnp.float32)
    hi = jnp.asarray(mj_model.jnt_range[i.limited, 1], jnp.float32)
    radius = jnp.asarray(mj_model.geom_size[i.capsules, 0], jnp.float32)
    half_lengths = jnp.asarray(mj_model.geom_size[i.capsules, 1], jnp.float32)

    def reset(key: Array, context: Array) -> mjx.Data:
        """(key, context[2]) -> dm_control random pose at rest, forwarded."""
        k_rot, k_jnt = jax.random.split(key)
        rooty = jax.random.uniform(k_rot, (1,), minval=-jnp.pi, maxval=jnp.pi)
        hinges = jax.random.uniform(k_jnt, (6,), minval=lo, maxval=hi)
        # rootz and rootx are unlimited slides: dm_control leaves them at 0.
        qpos = jnp.zeros(model.nq).at[i.rooty_qpos].set(rooty[0])
        qpos = qpos.at[i.legs_qpos].set(hinges)
        data = data0.replace(qpos=qpos, qvel=jnp.zeros(model.nv))
        return mjx.forward(apply_context(model, context), data)

    def step(data: mjx.Data, action: Array, context: Array):
        """(data, action[6], context[2]) -> (data', reward[], terminated[] = False)."""
        m = apply_context(model, context)
        data = data.replace(ctrl=jnp.clip(action, -1.0, 1.0).astype(jnp.float32))
        data = jax.lax.fori_loop(0, N_SUBSTEPS, lambda _, d: mjx.step(m, d), data)
        data = _sync(m, data)
        return data, reward(data), jnp.zeros((), bool)

    def render(data: mjx.Data, context: Array) -> Array:
        """(data, context[2]) -> [64, 64, 3] uint8 side view tracking the COM."""
        from envs import render as _render  # written separately; import when used

        seg_a, seg_b = capsule_segments(data, half_lengths)
        return _render.walker_frame(seg_a, seg_b, radius, data.subtree_com[i.torso, 0])

    return Physics(
        name="walker",
        obs_size=24,
        action_size=6,
        discrete=False,
        episode_length=EPISODE_LENGTH,
        contexts=CONTEXTS,
        reset=reset,
        step=step,
        observe=observe,
        render=render,
        reward_terms=reward_terms,
    )
