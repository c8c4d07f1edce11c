"""The config tree: every option and preset composes, validates and builds; schemas reject wrong
types and unknown keys; validate() rejects out-of-range values with one line naming the key."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONF, TINY, sweep_jobs
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import DictConfig, OmegaConf

from omniexp.agents.networks import ACTIVATIONS
from omniexp.build import (
    ConfigError,
    make_agent,
    make_buffer,
    make_env,
    make_noise_from_cfg,
    make_settings,
)
from omniexp.config import error_line, job_dir, register_resolvers, validate
from omniexp.schema import ACTIVATION_NAMES

GROUPS = ["env", "state", "action", "reward", "termination", "network", "agent", "trainer"]


def options(group: str) -> list[str]:
    """The selectable YAML options of a group (schemas ``base_*`` live in the ConfigStore)."""
    return sorted(p.stem for p in (Path(CONF) / group).glob("*.yaml"))


@contextmanager
def hydra_ctx() -> Iterator[None]:
    register_resolvers()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        yield


def composed(*overrides: str, hydra: bool = False) -> DictConfig:
    with hydra_ctx():
        return compose("config", overrides=list(overrides), return_hydra_config=hydra)


def build_and_step(cfg: DictConfig) -> None:
    """Everything run.py builds, plus one env step with a zero action."""
    validate(cfg)
    env = make_env(cfg)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = make_agent(cfg, obs_dim, act_dim)
    make_noise_from_cfg(cfg, act_dim)
    make_buffer(cfg, obs_dim, act_dim)
    make_settings(cfg)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (obs_dim,)
    action = agent.act(obs)
    assert action.shape == (act_dim,)
    obs, reward, *_ = env.step(np.zeros(act_dim, dtype=np.float32))
    assert np.isfinite(reward)


SELECTIONS = [
    *[f"{g}={o}" for g in GROUPS for o in options(g)],
    *[f"method={o}" for o in options("method")],
    *[f"experiment={o}" for o in options("experiment")],
    *[f"hparams_search={o}" for o in options("hparams_search")],
]


def test_every_group_has_options() -> None:
    for group in [*GROUPS, "method", "experiment", "hparams_search", "hydra/launcher"]:
        assert options(group), group
    assert {"paper_proposed", "paper_previous", "table5", "table6", "empty_map", "smoke"} <= set(
        options("experiment")
    )


@pytest.mark.parametrize("selection", SELECTIONS)
def test_every_option_and_preset_composes_and_builds(selection: str) -> None:
    cfg = composed(selection)
    build_and_step(cfg)


@pytest.mark.parametrize("launcher", options("hydra/launcher"))
def test_launcher_presets_compose_on_the_plugins(launcher: str) -> None:
    cfg = composed(f"hydra/launcher={launcher}", hydra=True)
    target = cfg.hydra.launcher._target_
    assert target.startswith("hydra_plugins.hydra_")
    if launcher == "parallel":
        assert target.endswith("JoblibLauncher") and cfg.hydra.launcher.n_jobs == 2
    elif launcher == "ray":
        assert target.endswith("RayLauncher") and cfg.hydra.launcher.ray.remote.num_cpus == 1
    else:
        assert "submitit" in target and cfg.hydra.launcher.cpus_per_task == 1
    assert cfg.trainer.torch_threads == 1  # one torch thread per job: no oversubscription


def test_schemas_type_every_group() -> None:
    cfg = composed("agent=td3", "action=heading")
    kinds = {g: OmegaConf.get_type(cfg[g]).__name__ for g in GROUPS}
    assert kinds == {
        "env": "EnvConfig",
        "state": "StateConfig",
        "action": "HeadingActionConfig",
        "reward": "RewardConfig",
        "termination": "TerminationConfig",
        "network": "NetworkConfig",
        "agent": "TD3Config",
        "trainer": "TrainerConfig",
    }
    assert OmegaConf.get_type(cfg.env.kinematics).__name__ == "KinematicsConfig"
    assert OmegaConf.get_type(cfg.agent.noise).__name__ == "NoiseConfig"
    assert cfg.agent.policy_delay == 2 and cfg.agent.gamma == 0.9  # TD3 keeps DDPG's values


#: (override, key the error names): caught by the schemas while composing.
SCHEMA_ERRORS = [
    ("env.dt=abc", "env.dt"),
    ("seed=1.5", "seed"),
    ("trainer.resume=maybe", "trainer.resume"),
    ("agent.gamma=[1]", "agent.gamma"),
    ("env.start=[a,2,0]", "env.start"),
    ("env.foo=1", "env.foo"),
    ("agent.policy_noise=0.1", "agent.policy_noise"),  # a TD3 key under agent=ddpg
    ("network.actor_hidden=[32,x]", "network.actor_hidden"),
]


@pytest.mark.parametrize(("override", "key"), SCHEMA_ERRORS)
def test_schemas_reject_wrong_types_and_unknown_keys(override: str, key: str) -> None:
    with pytest.raises(ConfigCompositionException) as info:
        composed(override)
    assert error_line(info.value).startswith(key)


def test_unknown_group_option_lists_the_allowed_ones() -> None:
    with pytest.raises(ConfigCompositionException) as info:
        composed("reward=nope")
    allowed = ", ".join(options("reward"))
    assert error_line(info.value) == f"reward: unknown option 'nope'; allowed: {allowed}"


#: (override, key the error names): caught by validate().
VALUE_ERRORS = [
    ("env.dt=0", "env.dt"),
    ("env.width=-1", "env.width"),
    ("env.height=0", "env.height"),
    ("env.d0=-0.5", "env.d0"),
    ("env.max_episode_steps=0", "env.max_episode_steps"),
    ("env.random_start_prob=1.5", "env.random_start_prob"),
    ("env.kinematics.wheel_radius=0", "env.kinematics.wheel_radius"),
    ("env.kinematics.body_radius=-0.1", "env.kinematics.body_radius"),
    ("env.kinematics.wheel_limit=0", "env.kinematics.wheel_limit"),
    ("env.kinematics.variant=fancy", "env.kinematics.variant"),
    ("env.kinematics.wheel_angles_deg=[0,120]", "env.kinematics.wheel_angles_deg"),
    ("env.obstacles.count=-1", "env.obstacles.count"),
    ("env.obstacles.diameter_range=[2.5,1.5]", "env.obstacles.diameter_range"),
    ("env.obstacles.clearance=-1", "env.obstacles.clearance"),
    ("env.obstacles.explicit=[[5,5,0]]", "env.obstacles.explicit"),
    ("env.obstacles.explicit=[5]", "env.obstacles.explicit"),
    ("env.start=[0,2,0]", "env.start"),
    ("env.target=[8,10.5,90]", "env.target"),
    ("env.target=[8,7.2]", "env.target"),
    ("env.width=5", "env.target"),  # the target (8, 7.2) now lies outside the map
    ("reward.k3=-1", "reward.k3"),
    ("reward.k4=-1", "reward.k4"),
    ("reward.k5=-1", "reward.k5"),
    ("reward.k6=-0.1", "reward.k6"),
    ("reward.scale=0", "reward.scale"),
    ("reward.r1=1000", "reward.r1"),
    ("network.activation=sigmoid", "network.activation"),
    ("network.critic_hidden=[32,0]", "network.critic_hidden"),
    ("agent.actor_lr=0", "agent.actor_lr"),
    ("agent.critic_lr=-1e-3", "agent.critic_lr"),
    ("agent.gamma=0", "agent.gamma"),
    ("agent.gamma=1.01", "agent.gamma"),
    ("agent.tau=0", "agent.tau"),
    ("agent.tau=2", "agent.tau"),
    ("agent.batch_size=0", "agent.batch_size"),
    ("agent.batch_size=20000", "agent.batch_size"),  # > agent.buffer_size
    ("agent.learning_starts=-1", "agent.learning_starts"),
    ("agent.grad_clip=0", "agent.grad_clip"),
    ("agent.caps_temporal=-1", "agent.caps_temporal"),
    ("agent.caps_spatial=-0.5", "agent.caps_spatial"),
    ("agent.preactivation_penalty=-0.1", "agent.preactivation_penalty"),
    ("agent.search_samples=1", "agent.search_samples"),
    ("agent.search_states=0", "agent.search_states"),
    ("agent.search_margin=-1", "agent.search_margin"),
    ("agent.search_weight=0", "agent.search_weight"),
    ("agent.her.goals=-1", "agent.her.goals"),
    ("agent.her.strategy=episode", "agent.her.strategy"),
    ("agent.noise.kind=pink", "agent.noise.kind"),
    ("agent.noise.decay=0", "agent.noise.decay"),
    ("agent.noise.decay_unit=hour", "agent.noise.decay_unit"),
    ("agent.noise.sigma0=-0.5", "agent.noise.sigma0"),
    ("trainer.total_steps=0", "trainer.total_steps"),
    ("trainer.eval_interval=-1", "trainer.eval_interval"),
    ("trainer.log_interval=0", "trainer.log_interval"),
    ("trainer.torch_threads=0", "trainer.torch_threads"),
    ("trainer.objective=accuracy", "trainer.objective"),
    ("seed=-1", "seed"),
    ("+env.foo=1", "env.foo"),  # '+' adds keys past OmegaConf's struct flag
    ("+state.scale=2", "state.scale"),
]


@pytest.mark.parametrize(("override", "key"), VALUE_ERRORS)
def test_validate_rejects_bad_values_in_one_line(override: str, key: str) -> None:
    cfg = composed(override)
    with pytest.raises(ConfigError) as info:
        validate(cfg)
    message = str(info.value)
    assert message.startswith(f"{key}: ") and "\n" not in message
    assert "must be" in message or "unknown key" in message


def test_path_direction_with_relabelling_needs_line_of_sight() -> None:
    """Without it every relabelled target out of sight would build a path distance field."""
    with pytest.raises(ConfigError, match=r"^agent\.her\.line_of_sight: must be true with"):
        validate(composed("experiment=any_pose", "state.path_direction=true"))
    with pytest.raises(ConfigError, match=r"^state\.path_resolution: must be > 0"):
        validate(composed("experiment=any_pose", "state.path_resolution=0"))
    validate(
        composed("experiment=any_pose", "state.path_direction=true", "agent.her.line_of_sight=true")
    )
    validate(composed("experiment=any_pose", "state.path_direction=true", "agent.her.goals=0"))


def test_validate_rejects_bad_td3_values() -> None:
    for override, key in [("agent.policy_delay=0", "agent.policy_delay")] + [
        (f"agent.{k}=-0.1", f"agent.{k}") for k in ("policy_noise", "noise_clip")
    ]:
        with pytest.raises(ConfigError, match=f"^{key}: must be"):
            validate(composed("agent=td3", override))


def test_validated_activations_are_the_networks_ones() -> None:
    """validate() checks ``network.activation`` against a torch-free copy of the names."""
    assert tuple(ACTIVATIONS) == ACTIVATION_NAMES


def test_presets_set_the_paper_methods() -> None:
    proposed = composed("experiment=paper_proposed")
    assert proposed.state._target_.endswith("PoseState")
    assert proposed.action._target_.endswith("WheelSpeeds")
    assert set(proposed.termination.rules) == {"collision", "out_of_map", "distance_increase"}
    assert proposed.reward.terms.orientation is not None
    previous = composed("experiment=paper_previous")
    assert previous.state._target_.endswith("XYState")
    assert previous.action._target_.endswith("Heading") and previous.action.step_length == 0.1
    assert set(previous.termination.rules) == {"collision", "out_of_map", "target_region"}
    assert previous.reward.terms.orientation is None
    assert previous.reward.terms.orientation_change is None
    assert composed("experiment=empty_map").env.obstacles.count == 0


@pytest.mark.parametrize("method", ["paper_proposed", "paper_previous"])
def test_experiment_paper_presets_are_aliases_of_the_methods(method: str) -> None:
    """``experiment=paper_*`` (the documented one-run commands) compose exactly what
    ``method=paper_*`` does; the alias file holds nothing but that choice."""
    assert composed(f"experiment={method}") == composed(f"method={method}")
    alias = yaml.safe_load((Path(CONF) / "experiment" / f"{method}.yaml").read_text())
    assert alias == {"defaults": [{"override /method": method}]}


def test_smoke_preset_matches_the_tiny_test_budget() -> None:
    assert composed("experiment=smoke") == composed(*TINY)


def preset_jobs(preset: str) -> list[list[str]]:
    """The jobs Hydra's basic sweeper launches for ``-m experiment=<preset>``."""
    cfg = composed(f"experiment={preset}", hydra=True)
    params = [f"{key}={value}" for key, value in cfg.hydra.sweeper.params.items()]
    return sweep_jobs([*params, f"experiment={preset}"])


def test_table5_sweeps_both_methods_times_ten_seeds() -> None:
    jobs = preset_jobs("table5")
    pairs = {(j[0], j[1]) for j in jobs}
    assert len(jobs) == 20 and len(pairs) == 20
    assert pairs == {
        (f"method={m}", f"seed={s}")
        for m in ("paper_previous", "paper_proposed")
        for s in range(10)
    }
    for method, state in (("paper_previous", "XYState"), ("paper_proposed", "PoseState")):
        cfg = composed("experiment=table5", f"method={method}", "seed=7")
        assert cfg.state._target_.endswith(state) and cfg.seed == 7
        build_and_step(cfg)


def test_table6_sweeps_target_orientations_times_seeds() -> None:
    jobs = preset_jobs("table6")
    angles = sorted({int(j[0].split("=")[1]) for j in jobs})
    assert angles == list(range(30, 301, 30))
    assert len(jobs) == 10 * 5
    cfg = composed("experiment=table6", "env.target.2=240")
    assert list(cfg.env.target) == [8.0, 7.2, 240.0]
    assert cfg.state._target_.endswith("PoseState")
    env = make_env(cfg)
    assert env.target[2] == pytest.approx(np.radians(240.0))


def test_optuna_search_space_covers_k3_to_k6() -> None:
    cfg = composed("hparams_search=optuna_k3_k6", hydra=True)
    sweeper = cfg.hydra.sweeper
    assert sweeper._target_.endswith("OptunaSweeper") and sweeper.direction == "minimize"
    assert set(sweeper.params) == {f"reward.k{i}" for i in range(3, 7)}
    assert cfg.trainer.objective == "final_position_error"


@pytest.mark.parametrize(
    ("overrides", "seed", "expected"),
    [
        ("", 3, "base/seed=3"),
        (
            "experiment=table5,method=paper_previous",
            0,
            "experiment=table5,method=paper_previous/seed=0",
        ),
        ("state._target_=a/b", 1, "state._target_=a_b/seed=1"),
    ],
)
def test_job_dir_names(overrides: str, seed: int, expected: str) -> None:
    assert job_dir(overrides, seed) == expected
