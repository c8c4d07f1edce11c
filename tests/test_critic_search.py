"""The critic's search over actions (omniexp/agents/search.py) and ``omniexp.evaluate
--critic-search``: a deterministic policy that is never rated below the actor's."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_evaluate import RANDOM
from test_trainer import run_tiny

from omniexp.agents.search import SEARCH_STD, CriticSearch, QFunction, SearchPolicy
from omniexp.evaluate import ACTORS_FILE, main


def prefers(best: np.ndarray) -> QFunction:
    """A critic that rates an action by minus its squared distance to ``best``."""
    return lambda obs, actions: -((actions - best) ** 2).sum(axis=1)


def test_the_search_rates_the_greedy_action_against_uniform_and_local_candidates() -> None:
    search = CriticSearch(prefers(np.zeros(3, dtype=np.float32)), 3, samples=64, seed=1)
    greedy = np.array([0.95, -0.95, 0.5], dtype=np.float32)
    c = search.candidates(greedy)
    assert c.shape == (65, 3) and c.dtype == np.float32 and np.array_equal(c[0], greedy)
    assert np.abs(c).max() <= 1.0  # local candidates are clipped to the action box
    assert np.all(np.abs(c[33:] - greedy) <= 4 * SEARCH_STD + 1e-6)
    obs = np.zeros(5, dtype=np.float32)
    gap, best = search.rate(obs, greedy)
    assert gap == pytest.approx(float((greedy**2).sum() - (best**2).sum()))
    assert gap > 1.0 and (best**2).sum() < 0.5  # a uniform candidate nearer the optimum
    # an actor at the critic's optimum keeps its action: no gap, the greedy one chosen
    gap, best = search.rate(obs, np.zeros(3, dtype=np.float32))
    assert gap == 0.0 and not best.any()
    # the policy is deterministic: the same candidates at every call and for the same seed
    policy = SearchPolicy(lambda o: greedy, search)
    again = CriticSearch(prefers(np.zeros(3, dtype=np.float32)), 3, samples=64, seed=1)
    assert np.array_equal(policy(obs), policy(obs + 1))
    assert np.array_equal(policy(obs), SearchPolicy(lambda o: greedy, again)(obs))
    with pytest.raises(ValueError, match="samples must be >= 2"):
        CriticSearch(prefers(greedy), 3, samples=1)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("run")
    run_tiny(run_dir, *RANDOM, "trainer.test_episodes=6")
    return run_dir


def test_critic_search_evaluates_from_the_checkpoint_and_from_a_collected_summary(
    run: Path, tmp_path: Path
) -> None:
    args = ["--policy", "last", "--episodes", "4", "--seed", "3", "--critic-search", "32"]
    assert main([str(run), *args]) == 0
    record = json.loads((run / "evaluation_critic_search.json").read_text())
    assert record["policy"] == "last+critic_search32" and record["critic_search"] == 32
    assert len(record["episodes"]) == 4
    assert not (run / "evaluation.json").exists()  # never the greedy evaluation's file
    # results/collect.sh's actors.pt now carries the online critic: the same episodes
    summary = tmp_path / "seed0"
    collect = Path(__file__).parents[1] / "results" / "collect.sh"
    env = {**os.environ, "PYTHON": sys.executable}
    subprocess.run(["bash", str(collect), str(run), str(summary)], check=True, env=env)
    assert "critic" in torch.load(summary / ACTORS_FILE, weights_only=False)["agent"]
    assert main([str(summary), *args, "--out", str(tmp_path / "s.json")]) == 0
    assert json.loads((tmp_path / "s.json").read_text())["episodes"] == record["episodes"]
    # a summary exported before the critic was: a one-line error naming what is missing
    saved = torch.load(summary / ACTORS_FILE, weights_only=False)
    del saved["agent"]["critic"]
    torch.save(saved, summary / ACTORS_FILE)
    before = (summary / "evaluation_critic_search.json").read_text()  # copied by collect.sh
    assert main([str(summary), *args]) == 2
    assert (summary / "evaluation_critic_search.json").read_text() == before  # not overwritten


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--critic-search", "1"], "error: --critic-search: must be >= 2"),
        (["--critic-search", "8", "--controller", "reference"], "error: --critic-search:"),
    ],
)
def test_bad_critic_search_arguments_are_one_line_errors(
    run: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    assert main([str(run), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(message)


def test_policy_and_critic_come_from_one_read_of_the_checkpoint(
    run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``checkpoints/last.pt`` holds the replay buffer (~300 MB in a real run): the search
    reads it once for the actor and the critic, which are those of the two loaders."""
    import omniexp.train.checkpoint as checkpoint
    from omniexp.evaluate import _load_config, load_critic, load_policy, load_policy_and_critic

    cfg = _load_config(run)
    state = checkpoint.load_checkpoint(run / "checkpoints" / "last.pt")
    obs_dim, act = state["agent"]["actor"]["net.0.weight"].shape[1], 3
    obs = np.linspace(-1, 1, obs_dim * 5, dtype=np.float32).reshape(5, obs_dim)
    actions = np.zeros((5, act), dtype=np.float32)
    greedy = load_policy(run, cfg, obs_dim, act, "last")(obs[0])
    values = load_critic(run, cfg, obs_dim, act)(obs, actions)
    reads: list[object] = []
    real = checkpoint.load_checkpoint
    monkeypatch.setattr(checkpoint, "load_checkpoint", lambda p: reads.append(p) or real(p))
    policy, q = load_policy_and_critic(run, cfg, obs_dim, act, "last")
    assert len(reads) == 1
    assert np.array_equal(policy(obs[0]), greedy)
    assert np.array_equal(q(obs, actions), values)
