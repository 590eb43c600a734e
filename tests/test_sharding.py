"""Agent-axis mesh: device counts that divide the agents, padding, caps, the XLA flag helper."""

import os

import jax
import jax.numpy as jnp
import numpy as np

from mjx_dreamer.loop import cores, sharding


def test_agent_mesh_uses_devices_that_divide_the_agents():
    assert len(jax.devices()) == 2  # conftest: two XLA host devices
    assert sharding.agent_mesh(4).size == 2
    assert sharding.agent_mesh(10).devices.shape == (2,)
    assert sharding.agent_mesh(3).size == 2  # 2 per device, one of them a pad
    assert sharding.agent_mesh(5).size == 2
    assert sharding.agent_mesh(1) is None
    assert sharding.agent_mesh(4, max_devices=1) is None


def test_use_host_devices_keeps_a_flag_the_user_set(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=7")
    sharding.use_host_devices(2)
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=7"
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    sharding.use_host_devices(3)
    assert os.environ["XLA_FLAGS"] == (
        "--xla_dump_to=/tmp/x --xla_force_host_platform_device_count=3"
    )


def test_host_devices_default_to_the_cores_the_process_may_use(monkeypatch):
    """Under taskset or a batch job's allocation the devices follow the affinity, not
    the machine's core count (one device per usable core)."""
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {3}, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    monkeypatch.setenv("XLA_FLAGS", "")
    sharding.use_host_devices()
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=1"
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 5}, raising=False)
    monkeypatch.setenv("XLA_FLAGS", "")
    sharding.use_host_devices()
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2"


def test_core_shares_give_each_process_its_own_cores():
    """The split of bench/share.py --pin and study.py together=k: disjoint equal shares
    that cover every core where k divides them, one core each (in turn) past that."""
    assert cores.core_shares(1, [0, 1]) == [[0, 1]]
    assert cores.core_shares(2, [0, 1]) == [[0], [1]]
    assert cores.core_shares(2, [2, 3, 6, 7]) == [[2, 3], [6, 7]]
    assert cores.core_shares(3, [0, 1, 2, 3]) == [[0], [1], [2, 3]]
    assert cores.core_shares(3, [0, 1]) == [[0], [1], [0]]
    flags = "--xla_dump_to=/tmp/x --xla_force_host_platform_device_count=2"
    assert cores.with_host_devices(flags, 1) == (
        "--xla_dump_to=/tmp/x --xla_force_host_platform_device_count=1"
    )


def test_an_agent_count_the_devices_do_not_divide_is_padded_and_each_agent_is_its_own():
    """5 agents on 2 devices run as 6 (3 each); the pad's results are dropped and every
    real agent gets what the one-device program gives it, carry and all, over calls."""
    mesh = sharding.agent_mesh(5)

    def step(carry, w):  # a per-agent product and an agent-dependent update
        h = jnp.tanh(carry["h"] @ w)
        return {"h": h, "n": carry["n"] + 1}, h.sum()

    carry = {"h": jnp.arange(5 * 8 * 4.0).reshape(5, 8, 4) / 100, "n": jnp.zeros(5)}
    w = jax.random.normal(jax.random.PRNGKey(0), (5, 4, 4))
    padded = sharding.over_agents(step, mesh, donate=True)
    alone = sharding.over_agents(step, None)
    copy = lambda t: jax.tree.map(jnp.array, t)  # the padded program donates its carry
    got, want = (copy(carry), w), (carry, w)
    for _ in range(3):  # the carry goes back in, as the training chunks do
        (c, s), (c0, s0) = padded(*got), alone(*want)
        got, want = (c, w), (c0, w)
    assert c["h"].shape == (5, 8, 4) and s.shape == (5,)
    assert c["n"].tolist() == [3.0] * 5
    np.testing.assert_allclose(np.asarray(c["h"]), np.asarray(c0["h"]), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(s), np.asarray(s0), rtol=1e-6)
    assert not np.allclose(np.asarray(s[0]), np.asarray(s[1]))  # agents differ
    lowered = padded.lower(copy(carry), w).as_text()
    assert "6x8x4" in lowered or "3x8x4" in lowered  # the padded agent axis
