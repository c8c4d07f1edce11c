"""The training loop: bootstrap masks, greedy evaluation, TensorBoard, determinism, NaN guard."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import CONF, TINY
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.plugins.hparams import metadata as hp_metadata

from omniexp.agents.ddpg import NonFiniteError
from omniexp.build import make_env, make_trainer
from omniexp.config import register_resolvers
from omniexp.env.rollout import run_episode
from omniexp.run import train
from omniexp.train.tblog import RunLogger

#: metrics.json keys that measure the machine, not the run.
UNSTABLE = {"wall_time_s", "steps_per_second", "code_version"}


def compose_tiny(*overrides: str) -> DictConfig:
    register_resolvers()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="config", overrides=[*TINY, *overrides])


def run_tiny(run_dir: Path, *overrides: str) -> dict[str, Any]:
    """``omniexp.run.train`` in this process, into ``run_dir`` (Hydra would create it)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    return train(compose_tiny(*overrides), run_dir)


class Killed(Exception):
    """Raised by :func:`run_killed_and_resumed` right after a checkpoint."""


def run_killed_and_resumed(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    overrides: list[str],
    kill_step: int,
    at_kill: Callable[[Any], None] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """A tiny run into ``whole``; the same run into ``cut``, killed right after its
    checkpoint at ``kill_step`` (``at_kill(trainer)`` checks its state there) and resumed.
    Returns both metrics without the keys that measure the machine; the caller compares."""
    from omniexp.train.trainer import Trainer

    want = run_tiny(tmp_path / "whole", *overrides)
    save = Trainer.save

    def save_then_die(self: Trainer, logger: Any = None) -> None:
        save(self, logger)
        if self.step == kill_step:
            if at_kill is not None:
                at_kill(self)
            raise Killed

    monkeypatch.setattr(Trainer, "save", save_then_die)
    with pytest.raises(Killed):
        run_tiny(tmp_path / "cut", *overrides)
    monkeypatch.setattr(Trainer, "save", save)
    got = run_tiny(tmp_path / "cut", *overrides, "trainer.resume=true")
    unstable = {*UNSTABLE, "resumed"}
    return (
        {k: v for k, v in got.items() if k not in unstable},
        {k: v for k, v in want.items() if k not in unstable},
    )


def events(run_dir: Path) -> EventAccumulator:
    acc = EventAccumulator(str(run_dir / "tb"), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    return acc


def stable(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in metrics.items() if k not in UNSTABLE}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One in-process tiny run (300 steps, evaluations at 150 and 300) with images."""
    run_dir = tmp_path_factory.mktemp("run")
    torch.set_num_threads(2)
    run_tiny(run_dir, "trainer.eval_images=true")
    return run_dir


def test_torch_uses_one_thread_by_default(tiny_run: Path) -> None:
    assert compose_tiny().trainer.torch_threads == 1
    assert torch.get_num_threads() == 1  # train() set it, from 2


def test_tensorboard_namespaces_images_and_unique_steps(tiny_run: Path) -> None:
    acc = events(tiny_run)
    scalars = set(acc.Tags()["scalars"])
    terms = set(compose_tiny().reward.terms)
    expected = {
        "train/return",
        "train/final_position_error",
        "train/orientation_error_deg",
        "eval/final_position_error",
        "eval/orientation_error_deg",
        "eval/success",
        "eval/return",
        "eval/q_start",
        "losses/critic_loss",
        "losses/actor_loss",
        "losses/q_mean",
        "charts/sps",
        "charts/noise_sigma",
        *(f"reward/{t}" for t in terms),
    }
    assert expected <= scalars, expected - scalars
    for tag in scalars:
        steps = [e.step for e in acc.Scalars(tag)]
        assert steps == sorted(set(steps)), tag
    assert [e.step for e in acc.Scalars("eval/return")] == [150, 300]
    assert [e.step for e in acc.Images("eval/trajectory")] == [150, 300]
    # training losses start after the P random steps
    assert min(e.step for e in acc.Scalars("losses/critic_loss")) > 100
    sigma = acc.Scalars("charts/noise_sigma")
    assert sigma[0].value == pytest.approx(0.5) and sigma[-1].value < 0.5  # decays per episode


def test_hparams_in_the_runs_own_writer(tiny_run: Path) -> None:
    acc = events(tiny_run)
    content = acc.PluginTagToContent(hp_metadata.PLUGIN_NAME)
    assert set(content) == {
        hp_metadata.EXPERIMENT_TAG,
        hp_metadata.SESSION_START_INFO_TAG,
        hp_metadata.SESSION_END_INFO_TAG,
    }
    start = hp_metadata.parse_session_start_info_plugin_data(
        content[hp_metadata.SESSION_START_INFO_TAG]
    )
    assert start.hparams["reward.k3"].number_value == 10.0
    assert start.hparams["seed"].number_value == 0
    assert start.hparams["agent._target_"].string_value == "omniexp.agents.ddpg.DDPG"
    assert "trainer.resume" not in start.hparams  # operational keys are no hyperparameters
    experiment = hp_metadata.parse_experiment_plugin_data(content[hp_metadata.EXPERIMENT_TAG])
    metric_tags = {m.name.tag for m in experiment.metric_infos}
    assert "hparam/final_position_error" in metric_tags
    final = json.loads((tiny_run / "metrics.json").read_text())
    [event] = acc.Scalars("hparam/final_position_error")
    assert event.value == pytest.approx(final["final_position_error"])
    assert not [p for p in (tiny_run / "tb").iterdir() if p.is_dir()]  # no add_hparams sub-run


def test_outputs_match_the_final_evaluation(tiny_run: Path) -> None:
    metrics = json.loads((tiny_run / "metrics.json").read_text())
    evals = [json.loads(line) for line in (tiny_run / "evaluations.jsonl").read_text().splitlines()]
    assert [e["step"] for e in evals] == [150, 300]
    assert evals[-1]["final_position_error"] == metrics["final_position_error"]
    path = np.load(tiny_run / "final_path.npy")
    assert path.shape == (metrics["episode_length"] + 1, 3)
    assert metrics["env_steps"] == 300 and metrics["resumed"] is False


def test_same_seed_same_numbers_other_seed_differs(tiny_run: Path, tmp_path: Path) -> None:
    run_tiny(tmp_path / "again")
    run_tiny(tmp_path / "seed1", "seed=1")
    first = json.loads((tiny_run / "metrics.json").read_text())
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    other = json.loads((tmp_path / "seed1" / "metrics.json").read_text())
    assert stable(again) == stable(first)
    assert (tmp_path / "again" / "evaluations.jsonl").read_text() == (
        tiny_run / "evaluations.jsonl"
    ).read_text()
    np.testing.assert_array_equal(
        np.load(tmp_path / "again" / "final_path.npy"), np.load(tiny_run / "final_path.npy")
    )
    assert other["seed"] == 1
    assert other["return"] != first["return"]
    assert other["q_start"] != first["q_start"]


@pytest.mark.parametrize("always_terminate", [False, True])
def test_buffer_masks_terminated_not_truncated(tmp_path: Path, always_terminate: bool) -> None:
    trainer = make_trainer(
        compose_tiny("trainer.total_steps=50", "env.max_episode_steps=7"), tmp_path
    )
    trainer.env.terminations = {"always": lambda t: True} if always_terminate else {}
    with RunLogger(tmp_path / "tb") as logger:
        trainer.train(logger)
    stored = trainer.buffer.terminated[: len(trainer.buffer)]
    assert len(stored) == 50
    if always_terminate:  # every step terminates: nothing bootstraps
        assert np.all(stored == 1.0) and trainer.episode == 50
    else:  # every episode is cut by the step limit: all transitions bootstrap
        assert np.all(stored == 0.0) and trainer.episode == 50 // 7


def test_evaluation_is_greedy_on_its_own_env(tmp_path: Path) -> None:
    cfg = compose_tiny("agent.noise.sigma0=1.0", "agent.noise.decay=1.0")
    trainer = make_trainer(cfg, tmp_path)
    trainer.obs, _ = trainer.env.reset(seed=0)
    for _ in range(5):
        trainer.obs, *_ = trainer.env.step(np.full(trainer.env.action_space.shape, 0.5))
    train_state = trainer.env.get_state()
    rng_state = trainer.rng.bit_generator.state
    with RunLogger(tmp_path / "tb") as logger:
        first = trainer.evaluate(logger)
        second = trainer.evaluate(logger)
    reference = run_episode(make_env(cfg), trainer.agent.act)  # mu(s), no noise
    assert first == second
    assert first["final_position_error"] == reference.metrics["final_position_error"]
    np.testing.assert_array_equal(trainer.last_path, reference.path)
    np.testing.assert_array_equal(trainer.env.get_state()["path"], train_state["path"])
    assert trainer.rng.bit_generator.state == rng_state  # evaluation draws no noise
    assert trainer.eval_env.world.obstacles.tolist() == trainer.env.world.obstacles.tolist()


def test_progress_bar_shows_speed_return_and_errors(tiny_run: Path, tmp_path: Path) -> None:
    trainer = make_trainer(compose_tiny("trainer.total_steps=120"), tmp_path)
    with RunLogger(tmp_path / "tb") as logger:
        trainer.train(logger)
    assert set(trainer._postfix(123.4)) == {"sps", "ret", "pos_err", "ori_err"}


def test_checkpoint_refuses_non_finite_state_and_keeps_the_last_good_one(tmp_path: Path) -> None:
    trainer = make_trainer(compose_tiny("trainer.total_steps=20"), tmp_path)
    with RunLogger(tmp_path / "tb") as logger:
        trainer.train(logger)
        trainer.save(logger)
        good = trainer.ckpt_path.read_bytes()
        with torch.no_grad():
            next(trainer.agent.critic.parameters()).view(-1)[0] = float("nan")
        with pytest.raises(NonFiniteError, match=r"critic.*last good checkpoint kept"):
            trainer.save(logger)
    assert trainer.ckpt_path.read_bytes() == good


def test_divergence_stops_with_step_and_checkpoint_in_the_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    trainer = make_trainer(compose_tiny("trainer.checkpoint_interval=50"), tmp_path)
    update = trainer.agent.update

    def diverging(batch: Any) -> dict[str, float]:
        if trainer.step > 120:
            batch.rewards[:] = np.inf
        return update(batch)

    monkeypatch.setattr(trainer.agent, "update", diverging)
    with RunLogger(tmp_path / "tb") as logger, pytest.raises(NonFiniteError) as info:
        trainer.train(logger)
    message = str(info.value)
    assert "env step 121" in message and str(trainer.ckpt_path) in message
    assert "agent.critic_lr" in message


def test_purge_step_hides_a_killed_writers_later_events(tmp_path: Path) -> None:
    # TensorBoard reads a folder's event files in name order; the name starts with the
    # creation time in whole seconds (then host, pid, and a per-process counter that does
    # not sort numerically), so writers here are a second apart, as processes always are.
    with RunLogger(tmp_path / "tb", purge_step=0) as first:
        for step in range(1, 11):
            first.scalars({"x": step}, step)
    time.sleep(1.05)
    with RunLogger(tmp_path / "tb", purge_step=7) as resumed:  # checkpoint at step 6
        for step in range(7, 13):
            resumed.scalars({"x": 100 + step}, step)
    acc = events(tmp_path)
    assert [(e.step, e.value) for e in acc.Scalars("x")] == [
        *((s, float(s)) for s in range(1, 7)),
        *((s, 100.0 + s) for s in range(7, 13)),
    ]
    time.sleep(1.05)
    with RunLogger(tmp_path / "tb", purge_step=0) as fresh:  # a fresh start hides everything
        fresh.scalars({"x": -1.0}, 1)
    assert [(e.step, e.value) for e in events(tmp_path).Scalars("x")] == [(1, -1.0)]
