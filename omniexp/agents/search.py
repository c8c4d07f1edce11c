"""The critic's search over actions at a state: one step of policy improvement on a trained
deterministic actor (TD3 / DDPG) by its own critic, at act time (:class:`CriticSearch`) or as
the actor's regression target in training (:func:`search_targets`).

At a state with observation ``obs`` the search rates M + 1 candidate actions with the critic:
the actor's greedy action, M/2 uniform in [-1, 1]^act_dim and M/2 Gaussian around the greedy
one (std :data:`SEARCH_STD`, clipped to the action box). The random parts are drawn once
from a fixed seed, so the search, and a policy that acts with it, is deterministic. The
greedy action is a candidate: the chosen action is never rated below it.

:class:`CriticVote` rates the actions of several trained actors (e.g. one run's per training
seed) by their critics and acts with the best rated: an ensemble of runs as one controller.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

#: (obs (N, obs_dim) float32, actions (N, act_dim) float32) -> Q (N,)
QFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]
Policy = Callable[[np.ndarray], np.ndarray]
SEARCH_STD = 0.2  # std of the candidates around the greedy action (normalised action units)


def critic_q(agent: Any) -> QFunction:
    """The agent's online critic as a :data:`QFunction` (the min over TD3's twins)."""
    import torch

    from omniexp.agents.ddpg import critic_nets

    nets = critic_nets(agent.critic)

    def q(obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            o, a = torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(actions)
            values = torch.stack([net(o, a).reshape(-1) for net in nets]).amin(dim=0)
        return values.numpy()

    return q


def search_targets(
    critics: Sequence[Any], obs: Any, action: Any, samples: int, margin: float
) -> tuple[Any, Any, Any]:
    """The search of the module docstring at a batch of states, in torch (its RNG draws the
    candidates: ``samples - samples // 2`` uniform, then ``samples // 2`` Gaussian offsets).

    Args:
        critics: Q networks ``net(obs, action) -> (S, 1)``; a candidate's value is their min.
        obs: (S, obs_dim) states; action: (S, act_dim) the actor's actions there (detached).
        samples: M random candidates per state (>= 2). margin: the gap to count as better.

    Returns:
        (best, better, gap): the best candidate (S, act_dim), whether its value exceeds the
        actor's action's by more than ``margin`` (S, 1) float32 0/1, and that gap (S, 1) >= 0.
    """
    import torch

    s, act_dim = action.shape
    half = samples // 2
    uniform = torch.rand(s, samples - half, act_dim).mul_(2.0).sub_(1.0)
    local = (action[:, None] + SEARCH_STD * torch.randn(s, half, act_dim)).clamp_(-1.0, 1.0)
    candidates = torch.cat((action[:, None], uniform, local), 1)  # (S, M + 1, act_dim)
    flat_obs = obs[:, None].expand(s, samples + 1, obs.shape[1]).reshape(-1, obs.shape[1])
    flat_actions = candidates.reshape(-1, act_dim)
    values = torch.stack([net(flat_obs, flat_actions).reshape(s, -1) for net in critics])
    values = values.amin(dim=0)  # (S, M + 1)
    top, index = values.max(dim=1)
    gap = (top - values[:, 0])[:, None]
    best = candidates[torch.arange(s), index]
    return best, (gap > margin).to(torch.float32), gap


class CriticSearch:
    """The search of the module docstring with ``samples`` = M random candidates (>= 2),
    drawn from ``seed``."""

    def __init__(self, q: QFunction, act_dim: int, samples: int, seed: int = 0) -> None:
        if samples < 2:
            raise ValueError(f"critic search: samples must be >= 2, got {samples}")
        rng = np.random.default_rng(seed)
        half = samples // 2
        self.q = q
        self.uniform = rng.uniform(-1.0, 1.0, (samples - half, act_dim)).astype(np.float32)
        self.offsets = rng.normal(0.0, SEARCH_STD, (half, act_dim)).astype(np.float32)

    def candidates(self, greedy: np.ndarray) -> np.ndarray:
        """(M + 1, act_dim) float32: the greedy action (row 0), the uniform ones, the local ones."""
        greedy = np.asarray(greedy, dtype=np.float32)
        local = np.clip(greedy[None] + self.offsets, -1.0, 1.0)
        return np.concatenate([greedy[None], self.uniform, local])

    def rate(self, obs: np.ndarray, greedy: np.ndarray) -> tuple[float, np.ndarray]:
        """(gap, best): the best candidate's Q minus the greedy action's (>= 0) and that
        candidate (act_dim,); the first best one on ties, so the greedy action when it is."""
        actions = self.candidates(greedy)
        obs = np.repeat(np.asarray(obs, dtype=np.float32)[None], len(actions), axis=0)
        values = self.q(obs, actions)
        best = int(np.argmax(values))
        return float(values[best] - values[0]), actions[best]


class SearchPolicy:
    """A :data:`Policy` that acts with ``search``'s best candidate around ``policy``'s action."""

    def __init__(self, policy: Policy, search: CriticSearch) -> None:
        self.policy, self.search = policy, search

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.search.rate(obs, self.policy(obs))[1]


class CriticVote:
    """A :data:`Policy` of several trained deterministic actors acting as one: at each state
    every actor proposes its action, every critic rates every proposal, and the proposal
    with the highest mean rating is taken (the first on ties, so a vote of identical
    members is each member).

    Args:
        policies: K actors, obs (obs_dim,) -> action (act_dim,) in [-1, 1].
        critics: :data:`QFunction` s (each the min of its twins), usually the actors' own.
    """

    def __init__(self, policies: Sequence[Policy], critics: Sequence[QFunction]) -> None:
        if len(policies) < 2 or not critics:
            raise ValueError(
                f"critic vote: needs >= 2 actors and >= 1 critic, got {len(policies)} and "
                f"{len(critics)}"
            )
        self.policies, self.critics = list(policies), list(critics)

    def ratings(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(proposals (K, act_dim) float32, their mean ratings (K,))."""
        proposals = np.stack([np.asarray(p(obs), dtype=np.float32) for p in self.policies])
        states = np.repeat(np.asarray(obs, dtype=np.float32)[None], len(proposals), axis=0)
        values = np.stack([q(states, proposals) for q in self.critics])  # (critics, K)
        return proposals, values.mean(axis=0)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        proposals, rating = self.ratings(obs)
        return proposals[int(np.argmax(rating))]
