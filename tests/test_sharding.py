"""Agent-axis mesh: device counts that divide the agents, caps, the XLA flag helper."""

import os

import jax

from mjx_dreamer.loop import sharding


def test_agent_mesh_uses_devices_that_divide_the_agents():
    assert len(jax.devices()) == 2  # conftest: two XLA host devices
    assert sharding.agent_mesh(4).size == 2
    assert sharding.agent_mesh(10).devices.shape == (2,)
    assert sharding.agent_mesh(3) is None  # 3 agents do not split over 2 devices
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
