"""``actor_policy``: the greedy policy of an actor module, its numbers bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from omniexp.agents.networks import Actor, actor_policy


def module_actions(actor: Actor, obs: np.ndarray) -> list[np.ndarray]:
    with torch.no_grad():
        return [actor(torch.as_tensor(o)[None])[0].numpy() for o in obs]


@pytest.mark.parametrize("activation", ["tanh", "relu", "elu", "silu"])
def test_the_policy_computes_what_the_module_computes(activation: str) -> None:
    torch.manual_seed(0)
    actor = Actor(20, 3, hidden=(32, 256, 32), activation=activation)
    policy = actor_policy(actor)
    obs = np.random.default_rng(0).standard_normal((100, 20)).astype(np.float32)
    for got, want in zip([policy(o) for o in obs], module_actions(actor, obs), strict=True):
        np.testing.assert_array_equal(got, want)


def test_the_policy_reads_the_current_weights() -> None:
    torch.manual_seed(0)
    actor, other = Actor(3, 3), Actor(3, 3)
    policy = actor_policy(actor)
    obs = np.array([2.0, 2.0, 0.0], dtype=np.float32)
    before = policy(obs)
    actor.load_state_dict(other.state_dict())
    np.testing.assert_array_equal(policy(obs), module_actions(other, obs[None])[0])
    assert not np.array_equal(policy(obs), before)


def test_a_module_with_hooks_is_called_as_it_is() -> None:
    actor = Actor(3, 3)
    calls = []
    actor.net[0].register_forward_hook(lambda *args: calls.append(1))
    actor_policy(actor)(np.zeros(3, dtype=np.float32))
    assert calls == [1]
