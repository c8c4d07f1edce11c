"""The SB3 peer (benchmarks/peer_sb3.py) and ``omniexp.evaluate --sb3``: a model trained on
``omniexp/OmniPoseGoal-v0`` is judged on the episodes, rules and tolerance omniexp's policies
are judged on."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from omegaconf import DictConfig, OmegaConf

from omniexp import evaluate
from omniexp.build import make_env, make_goal_env
from omniexp.env.goal_env import GoalObserver
from omniexp.env.tasks import episode_set
from omniexp.sim.kinematics import Kinematics
from omniexp.train.protocol import SUMMARY_KEYS, Tolerance, run_set

ROOT = Path(__file__).resolve().parent.parent
ANY_POSE = ("experiment=any_pose", "env.max_episode_steps=300", "trainer.test_episodes=24")


class ScriptedModel:
    """A stand-in for an SB3 model: ``predict`` drives straight at the goal of a goal-env
    observation (position and heading, proportional, through the inverse kinematics), so
    that some episodes reach the pose and some hit an obstacle."""

    def __init__(self, width: float = 10.0, height: float = 10.0) -> None:
        self.width, self.height = width, height
        self.kinematics = Kinematics()
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-2, 2, (10,), np.float32),
                "achieved_goal": spaces.Box(-1, 1, (4,), np.float32),
                "desired_goal": spaces.Box(-1, 1, (4,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1, 1, (3,), np.float32)
        self.calls = 0

    @classmethod
    def load(cls, path: Path, **kwargs: Any) -> ScriptedModel:
        return cls()

    def predict(self, obs: dict[str, np.ndarray], deterministic: bool = False) -> tuple:
        assert deterministic
        self.calls += 1
        a, d = obs["achieved_goal"].astype(float), obs["desired_goal"].astype(float)
        ex, ey = (d[0] - a[0]) * self.width, (d[1] - a[1]) * self.height
        s, c = a[2], a[3]
        dtheta = math.atan2(d[2] * c - d[3] * s, d[3] * c + d[2] * s)
        gain = min(3.0, 0.5 / max(math.hypot(ex, ey), 1e-9))
        vx, vy = gain * (c * ex + s * ey), gain * (-s * ex + c * ey)
        wheels = self.kinematics.inverse_one(vx, vy, 2.0 * dtheta)
        action = np.clip(np.array(wheels) / self.kinematics.wheel_limit, -1, 1)
        return action.astype(np.float32), None


@pytest.fixture
def any_pose_yaml(compose_cfg: Callable[..., DictConfig], tmp_path: Path) -> Path:
    path = tmp_path / "resolved_config.yaml"
    path.write_text(OmegaConf.to_yaml(compose_cfg(*ANY_POSE), resolve=True))
    return path


@pytest.fixture
def scripted(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """A model file whose loading gives a :class:`ScriptedModel`."""
    monkeypatch.setattr(evaluate, "sb3_class", lambda path: ScriptedModel)
    model = tmp_path / "models" / "scripted.zip"
    model.parent.mkdir()
    model.write_bytes(b"")
    return model


def test_the_sb3_path_runs_the_episodes_of_the_goal_env_by_the_run_rules(
    any_pose_yaml: Path, scripted: Path
) -> None:
    """A scripted goal-env policy gives the same episodes, row for row, through
    ``omniexp.evaluate --sb3`` (the run's own evaluation env, observed by GoalObserver) and
    through the goal env itself on the run's test tasks under the run's termination rules."""
    assert evaluate.main([str(any_pose_yaml), "--sb3", str(scripted)]) == 0
    record = json.loads((scripted.parent / "evaluation.json").read_text())  # beside the model
    assert record["policy"] == "sb3:ScriptedModel"
    assert record["tolerance"] == {"position": 0.02, "orientation_deg": 1.0}

    cfg = OmegaConf.load(any_pose_yaml)
    assert isinstance(cfg, DictConfig)
    goal_env = make_goal_env(cfg)
    goal_env.env.terminations = make_env(cfg).terminations  # collision, out_of_map, pose_reached
    inner = goal_env.env
    model = ScriptedModel()
    tasks = episode_set(inner.task_distribution, inner.configured_task, 2, 24, "test")
    summary, rows = run_set(
        inner,
        lambda obs: model.predict(goal_env._observe(obs), deterministic=True)[0],
        tasks,
        Tolerance(0.02, 1.0),
    )
    assert record["episodes"] == json.loads(json.dumps(rows))
    assert record["summary"] == summary
    assert set(record["summary"]) == set(SUMMARY_KEYS)
    # the rules matter on these episodes: some reach the pose, some crash, all on test layouts
    assert 0 < summary["within_goal_rate"] < 1 and summary["collision_rate"] > 0
    assert {"pose_reached", "collision"} <= {r["termination"] for r in rows}
    assert all(r["episode_length"] <= 300 for r in rows)


def test_the_episodes_are_the_ones_an_omniexp_run_is_tested_on(
    any_pose_yaml: Path, scripted: Path
) -> None:
    """Same config, same test set: the reference controller's episodes on the config and the
    SB3 model's are the same tasks in the same order."""
    out = any_pose_yaml.parent / "floor.json"
    assert evaluate.main([str(any_pose_yaml), "--sb3", str(scripted), "--episodes", "5"]) == 0
    run_dir = any_pose_yaml.parent
    assert evaluate.main([str(run_dir), "--controller", "reference", "--episodes", "5",
                          "--out", str(out)]) == 0  # fmt: skip
    peer = json.loads((scripted.parent / "evaluation.json").read_text())["episodes"]
    floor = json.loads(out.read_text())["episodes"]
    keys = ("layout_seed", "start", "target")
    assert [[e[k] for k in keys] for e in peer] == [[e[k] for k in keys] for e in floor]


def test_the_observer_is_sized_by_the_config(compose_cfg: Callable[..., DictConfig]) -> None:
    cfg = compose_cfg(*ANY_POSE, "state.n_obstacles=3")
    assert make_goal_env(cfg).observation_space["observation"].shape == (13,)
    from omniexp.build import goal_observer

    assert isinstance(goal_observer(cfg), GoalObserver) and goal_observer(cfg).n_sensed == 9


@pytest.mark.parametrize(
    ("configs", "args", "message"),
    [
        (1, ["--controller", "reference"], "error: --sb3: drives the model; drop --controller"),
        (1, ["--policy", "best"], "--policy: an SB3 model has one policy"),
        (2, [], "error: --sb3: one model on one run folder or config YAML"),
    ],
)
def test_bad_sb3_arguments_are_one_line_errors(
    any_pose_yaml: Path,
    scripted: Path,
    capsys: pytest.CaptureFixture[str],
    configs: int,
    args: list[str],
    message: str,
) -> None:
    assert evaluate.main([*[str(any_pose_yaml)] * configs, "--sb3", str(scripted), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_a_config_file_needs_a_model(any_pose_yaml: Path, capsys: pytest.CaptureFixture) -> None:
    assert evaluate.main([str(any_pose_yaml)]) == 2
    assert "a config file has no policy; add --sb3" in capsys.readouterr().err


def load_peer_script() -> Any:
    spec = importlib.util.spec_from_file_location("peer_sb3", ROOT / "benchmarks" / "peer_sb3.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["peer_sb3"] = module
    spec.loader.exec_module(module)
    return module


def test_the_peer_starts_from_the_zoo_parking_values(
    compose_cfg: Callable[..., DictConfig],
) -> None:
    peer = load_peer_script()
    hp = peer.hyperparameters(compose_cfg("experiment=any_pose"), None, None)
    assert {k: hp[k] for k in ("gamma", "learning_rate", "tau", "batch_size", "ent_coef")} == {
        "gamma": 0.98, "learning_rate": 1.5e-3, "tau": 0.005, "batch_size": 512, "ent_coef": "auto"
    }  # fmt: skip
    assert hp["policy_kwargs"] == {"net_arch": [512, 512, 512]}
    assert hp["replay_buffer_kwargs"] == {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
    assert hp["learning_starts"] == 800  # one any_pose episode: HER samples finished episodes
    assert hp["buffer_size"] == 1_000_000  # the zoo's, = the 1M-step budget
    small = peer.hyperparameters(
        compose_cfg("experiment=any_pose", "trainer.total_steps=500000"), None, None
    )
    assert small["buffer_size"] == 500_000  # capped at the budget


@pytest.mark.slow
def test_a_trained_peer_is_evaluated_like_a_run(tmp_path: Path) -> None:
    """A few hundred steps of SAC + HER: the folder holds the model, its config and
    evaluation.json with the summary keys of a run's test_* figures, which omniexp.evaluate
    reproduces from the folder and from ``--sb3``."""
    peer, out = load_peer_script(), tmp_path / "peer"
    small = ["--net-arch", "32,32", "--batch-size", "32"]
    overrides = ["env.max_episode_steps=100", "trainer.test_episodes=6"]
    assert peer.main(["--steps", "300", "--seed", "1", "--out", str(out), *small, *overrides]) == 0
    assert {p.name for p in out.iterdir()} >= {
        "model.zip", "resolved_config.yaml", "peer.json", "metrics.json", "evaluation.json"
    }  # fmt: skip
    record = json.loads((out / "evaluation.json").read_text())
    assert record["policy"] == "sb3:SAC" and set(record["summary"]) == set(SUMMARY_KEYS)
    assert record["summary"]["episodes"] == len(record["episodes"]) == 6
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["env_steps"] == 300 and metrics["wall_time_s"] > 0
    assert {k: metrics[f"test_{k}"] for k in SUMMARY_KEYS} == record["summary"]
    assert evaluate.main([str(out), "--out", str(tmp_path / "again.json")]) == 0
    again = json.loads((tmp_path / "again.json").read_text())
    assert again["episodes"] == record["episodes"]
    config = out / "resolved_config.yaml"
    sb3 = tmp_path / "sb3.json"
    assert evaluate.main([str(config), "--sb3", str(out / "model.zip"), "--out", str(sb3)]) == 0
    assert json.loads(sb3.read_text())["summary"] == record["summary"]
    # the same folder refuses a second peer unless told
    assert peer.main(["--steps", "300", "--out", str(out)]) == 2


@pytest.mark.filterwarnings("ignore:The last trajectory in the replay buffer will be truncated")
def test_a_peer_stopped_by_time_resumes_from_its_checkpoint_to_the_budget(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """Part one stops on --max-minutes and leaves a checkpoint; --resume continues it to the
    budget in the folder's config, with the replay buffer it had, and counts both parts."""
    peer, out = load_peer_script(), tmp_path / "peer"
    small = ["--net-arch", "32,32", "--batch-size", "32"]
    overrides = ["env.max_episode_steps=100", "trainer.test_episodes=2"]
    timing = ["--max-minutes", "0.002", "--checkpoint-minutes", "0.001"]
    args = ["--steps", "400", "--out", str(out), *small, *timing, *overrides]
    assert peer.main(args) == 0
    first = json.loads((out / "checkpoint" / "progress.json").read_text())
    part = json.loads((out / "metrics.json").read_text())
    assert part["stopped"] == "time" and 0 < first["env_steps"] == part["env_steps"] < 400
    # a second start without --resume refuses to replace it; --resume with changes refuses
    assert peer.main(["--steps", "400", "--out", str(out)]) == 2
    assert peer.main(["--resume", "--out", str(out), "--steps", "500"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert peer.main(["--resume", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["env_steps"] == 400 and metrics["resumed"] == 1
    # the buffer came back (SB3 stores a step after the callback that stopped the part)
    assert metrics["replay_at_resume"] in (first["env_steps"] - 1, first["env_steps"])
    assert metrics["stopped"] == "budget" and metrics["wall_time_s"] > part["wall_time_s"]
    assert not (out / "checkpoint.new").exists()


def test_a_resumed_peer_drops_the_validations_past_its_checkpoint(tmp_path: Path) -> None:
    """A part killed after its last checkpoint validated steps the next part trains again:
    those rows go, the rest stay as they were."""
    peer, log = load_peer_script(), tmp_path / "evaluations.jsonl"
    rows = [{"step": s, "val_within_goal_rate": s / 1000} for s in (100, 200, 300)]
    log.write_text("".join(json.dumps(row) + "\n" for row in rows))
    peer.drop_validations_after(log, 250)
    assert [json.loads(line) for line in log.read_text().splitlines()] == rows[:2]
    peer.drop_validations_after(log, 250)  # nothing past it: the file is left alone
    assert [json.loads(line) for line in log.read_text().splitlines()] == rows[:2]
    peer.drop_validations_after(tmp_path / "none.jsonl", 250)  # no validations yet


def test_a_model_for_another_goal_env_is_a_one_line_error(
    any_pose_yaml: Path, compose_cfg: Callable[..., DictConfig], tmp_path: Path, capsys: Any
) -> None:
    from stable_baselines3 import SAC

    env = make_goal_env(compose_cfg(*ANY_POSE, "state.n_obstacles=3"))
    model = SAC("MultiInputPolicy", env, policy_kwargs={"net_arch": [8]}, device="cpu")
    model.save(tmp_path / "other.zip")
    assert evaluate.main([str(any_pose_yaml), "--sb3", str(tmp_path / "other.zip")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the model observes" in err[0] and "state.n_obstacles" in err[0]


def test_a_file_that_is_not_an_sb3_model_is_a_one_line_error(
    any_pose_yaml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import zipfile

    junk, foreign = tmp_path / "junk.zip", tmp_path / "foreign.zip"
    junk.write_text("not a zip")
    with zipfile.ZipFile(foreign, "w") as archive:
        archive.writestr("data", json.dumps({"policy_class": {"__module__": "os.path"}}))
    for model, message in ((junk, "not a Stable-Baselines3 model file"), (foreign, "saved by os")):
        assert evaluate.main([str(any_pose_yaml), "--sb3", str(model)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0]


def test_the_update_schedule_is_an_option_recorded_with_the_peer(
    tmp_path: Path, compose_cfg: Callable[..., DictConfig], capsys: pytest.CaptureFixture
) -> None:
    """--train-freq 4 (any_pose's 0.25 updates per robot-step) reaches SAC and peer.json, and
    SB3 then updates once every 4 env steps after learning_starts; 0 is a one-line error."""
    from stable_baselines3.common.save_util import load_from_zip_file

    peer, out = load_peer_script(), tmp_path / "peer"
    hp = peer.hyperparameters(compose_cfg("experiment=any_pose"), None, None, 4, 2)
    assert (hp["train_freq"], hp["gradient_steps"]) == (4, 2)
    small = ["--net-arch", "16,16", "--batch-size", "16", "--train-freq", "4"]
    overrides = ["env.max_episode_steps=100", "trainer.test_episodes=1"]
    assert peer.main(["--steps", "300", "--out", str(out), *small, *overrides]) == 0
    recorded = json.loads((out / "peer.json").read_text())["hyperparameters"]
    assert (recorded["train_freq"], recorded["gradient_steps"]) == (4, 1)
    data, _, _ = load_from_zip_file(out / "model.zip", device="cpu")
    assert data["_n_updates"] == (300 - 100) // 4  # learning_starts: one 100-step episode
    capsys.readouterr()
    assert peer.main(["--steps", "300", "--out", str(tmp_path / "p2"), "--train-freq", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: --train-freq: must be >= 1, got 0"
    assert peer.main(["--resume", "--out", str(out), "--gradient-steps", "2"]) == 2
