"""BraxAdapter: brax Env interface, brax training wrappers and a tiny brax PPO run."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax")  # the optional extra: pip install -e '.[brax]'
from brax.envs.wrappers import training as brax_training  # noqa: E402
from brax.training.agents.ppo import train as ppo  # noqa: E402

from envs import cartpole as cp  # noqa: E402
from envs.brax_env import BraxAdapter, ensure_brax_jax_compat  # noqa: E402

POOL = jnp.float32([[9.8, 0.5], [4.9, 0.35], [14.7, 0.75], [19.6, 1.0]])


def _env():
    return BraxAdapter(cp.make_physics("mjx"), POOL)


def test_adapter_interface():
    env = _env()
    assert env.action_size == 1 and env.observation_size == 4
    assert env.backend == "mjx" and env.unwrapped is env
    with pytest.raises(ValueError):
        BraxAdapter(cp.make_physics("carl"), POOL[:, :1])
    with pytest.raises(ValueError):
        BraxAdapter(cp.make_physics("carl"), POOL, obs="rgb")


def test_pixel_observations():
    render = pytest.importorskip("envs.render")
    if not hasattr(render, "cartpole_frame"):
        pytest.skip("envs.render.cartpole_frame not written yet")
    env = BraxAdapter(cp.make_physics("carl"), POOL, obs="pixels")
    state = env.reset(jax.random.PRNGKey(0))
    assert env.observation_size == {"pixels/view_0": (64, 64, 3)}
    image = np.asarray(state.obs["pixels/view_0"])
    assert image.shape == (64, 64, 3) and image.dtype == np.float32
    assert 0.0 <= image.min() < image.max() <= 1.0
    state = env.step(state, jnp.ones((1,)))
    assert np.any(np.asarray(state.obs["pixels/view_0"]) != image)  # the cart moved


def test_wrapped_env_pushes_cart_terminates_and_auto_resets():
    env = brax_training.wrap(_env(), episode_length=500, action_repeat=1)
    n, steps = 8, 40
    # Half the envs push with a = +0.7 (-> action 1, +F), half with a = -0.3 (-F).
    sign = jnp.where(jnp.arange(n) < n // 2, 1.0, -1.0)
    actions = jnp.broadcast_to(jnp.where(sign > 0, 0.7, -0.3)[:, None], (steps, n, 1))

    @jax.jit
    def run(key):
        state = env.reset(jax.random.split(key, n))

        def body(s, a):
            s = env.step(s, a)
            return s, (s.obs, s.done, s.info["steps"], s.info["context"])

        return state, jax.lax.scan(body, state, actions)[1]

    first, (obs, done, steps_seen, ctx) = run(jax.random.PRNGKey(0))
    obs, done = np.asarray(obs), np.asarray(done)
    # Every env's context comes from the pool and stays put (brax resets to the first
    # state, context included).
    ctx0 = np.asarray(first.info["context"])
    assert all(any(np.allclose(c, p) for p in np.asarray(POOL)) for c in ctx0)
    np.testing.assert_array_equal(np.asarray(ctx), np.broadcast_to(ctx0, ctx.shape))
    # The first step accelerates the cart toward the pushed side (|F/M| ~ 9 m/s^2).
    dv = obs[0, :, 1] - np.asarray(first.obs)[:, 1]
    np.testing.assert_array_less(0.1, dv * np.asarray(sign))
    # A constant push topples the pole well within 40 steps: done = terminated.
    assert np.all(done.any(0))
    t_done = done.argmax(0)
    for i in range(n):
        before = obs[: t_done[i], i]
        assert np.all(np.abs(before[:, 2]) <= cp.THETA_THRESHOLD)
        # brax's AutoResetWrapper hands back the first observation on the done step.
        np.testing.assert_array_equal(obs[t_done[i], i], np.asarray(first.obs)[i])
        assert int(steps_seen[t_done[i], i]) == t_done[i] + 1


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_brax_ppo_trains_on_cartpole():
    ensure_brax_jax_compat()
    make_policy, params, metrics = ppo.train(
        environment=_env(),
        num_timesteps=256,
        episode_length=500,
        num_envs=8,
        batch_size=8,
        unroll_length=8,
        num_minibatches=2,
        num_updates_per_batch=1,
        num_evals=1,
        num_eval_envs=4,
        use_pmap_on_reset=False,
        seed=0,
    )
    leaves = jax.tree.leaves(params)
    assert leaves and all(np.all(np.isfinite(x)) for x in leaves)
    assert "eval/episode_reward" in metrics
    assert all(np.all(np.isfinite(v)) for v in jax.tree.leaves(metrics))
    # A random-ish policy keeps a cart pole up for some steps, never past the limit.
    assert 1.0 <= float(metrics["eval/episode_reward"]) <= 500.0
    policy = make_policy(params, deterministic=True)
    action, _ = policy(jnp.zeros((1, 4)), jax.random.PRNGKey(0))
    assert action.shape == (1, 1) and np.all(np.abs(np.asarray(action)) <= 1.0)
