"""Build env, agent, noise, buffer and trainer settings from a composed Hydra config.

The pluggable pieces (state, action, reward terms, termination rules, agent class) are
``_target_`` nodes instantiated with :func:`hydra.utils.instantiate`; nothing here switches
on option names.
"""

from __future__ import annotations

import copy
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, cast

from hydra.errors import InstantiationException
from hydra.experimental.callback import Callback
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict, read_write

from omniexp.config import build_error, check_buffer_memory, error_line, validate
from omniexp.env.actions import ActionDefinition
from omniexp.env.goal_env import GoalObserver, OmniPoseGoalEnv
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rewards import RewardTerm
from omniexp.env.safety import SafetyFilter
from omniexp.env.states import StateDefinition
from omniexp.env.terminations import TerminationRule
from omniexp.env.vector_env import OmniPoseVectorEnv
from omniexp.errors import ConfigError  # re-exported: ``from omniexp.build import ConfigError``
from omniexp.sim.kinematics import Kinematics

if TYPE_CHECKING:  # the learner's side imports torch: only when an agent is built
    from omniexp.agents.ddpg import TD3
    from omniexp.agents.noise import GaussianNoise
    from omniexp.agents.replay import ReplayBuffer
    from omniexp.train.trainer import Trainer, TrainerSettings


def _instantiate(node: Any, key: str, kind: type) -> Any:
    """Instantiate a ``_target_`` node and check it is a ``kind``; errors name ``key``."""
    if not isinstance(node, Mapping | DictConfig) or "_target_" not in node:
        raise ConfigError(f"{key}: expected a node with _target_, got {node!r}")
    try:
        obj = instantiate(node)
    except InstantiationException as exc:
        raise build_error(exc, key, node) from exc
    if not isinstance(obj, kind):
        raise ConfigError(f"{key}: {node['_target_']} is not a {kind.__name__}")
    return obj


def _named(nodes: Any, key: str, kind: type) -> dict[str, Any]:
    if nodes is None:
        return {}
    if not isinstance(nodes, Mapping | DictConfig):
        raise ConfigError(f"{key}: expected a mapping of name -> term, got {type(nodes).__name__}")
    return {
        str(name): _instantiate(node, f"{key}.{name}", kind)
        for name, node in nodes.items()
        if node is not None
    }


def _env_kwargs(cfg: DictConfig, evaluation: bool) -> dict[str, Any]:
    """:class:`OmniPoseEnv` arguments of ``cfg.env`` and ``cfg.action``: the world, the
    kinematics, the task; not the state, reward or termination."""
    e = cfg.env
    kin = Kinematics(
        wheel_radius=float(e.kinematics.wheel_radius),
        body_radius=float(e.kinematics.body_radius),
        wheel_angles_deg=tuple(e.kinematics.wheel_angles_deg),
        variant=e.kinematics.variant,
        wheel_limit=float(e.kinematics.wheel_limit),
    )
    obstacles = e.obstacles
    explicit = obstacles.get("explicit")
    shield = e.get("safety_filter")
    return {
        "kinematics": kin,
        "action": _instantiate(cfg.action, "action", ActionDefinition),
        "dt": float(e.dt),
        "width": float(e.width),
        "height": float(e.height),
        "start": list(e.start),
        "target": list(e.target),
        "d0": float(e.d0),
        "max_episode_steps": int(e.max_episode_steps),
        "obstacles": cast(list[list[float]], OmegaConf.to_container(explicit))
        if explicit is not None
        else None,
        "obstacle_count": int(obstacles.count),
        "obstacle_diameter_range": list(obstacles.diameter_range),
        "layout_seed": int(obstacles.layout_seed),
        "clearance": float(obstacles.clearance),
        "random_start_prob": 0.0 if evaluation else float(e.get("random_start_prob", 0.0)),
        "task": cast(dict[str, Any], OmegaConf.to_container(e.task)) if "task" in e else None,
        "safety_filter": SafetyFilter(float(shield.margin), float(shield.rate))
        if shield is not None and shield.enabled
        else None,
    }


def make_env(
    cfg: DictConfig, render_mode: str | None = None, evaluation: bool = False
) -> OmniPoseEnv:
    """The env described by ``cfg.env``, ``cfg.state``, ``cfg.action``, ``cfg.reward`` and
    ``cfg.termination``. An ``evaluation`` env always starts from ``env.start``."""
    try:
        return OmniPoseEnv(
            **_env_kwargs(cfg, evaluation),
            state=_instantiate(cfg.state, "state", StateDefinition),
            rewards=_named(cfg.reward.terms, "reward.terms", RewardTerm),
            terminations=_named(cfg.termination.rules, "termination.rules", TerminationRule),
            reward_scale=float(cfg.reward.scale),
            render_mode=render_mode,
        )
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def make_vector_env(cfg: DictConfig, num_envs: int) -> OmniPoseVectorEnv:
    """``num_envs`` robots of the training env :func:`make_env` builds, batched: robot i is
    that env reset with seed ``seed + i`` (:class:`OmniPoseVectorEnv`)."""
    try:
        return OmniPoseVectorEnv(num_envs, env=make_env(cfg))
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def goal_observer(cfg: DictConfig) -> GoalObserver:
    """The goal env's observation for ``cfg``: obstacle sensing as ``cfg.state`` has it
    (``n_obstacles``, ``sensing_range``; the goal env's defaults for a state without)."""
    s = cfg.state
    try:
        return GoalObserver(int(s.get("n_obstacles", 2)), float(s.get("sensing_range", 2.0)))
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def make_goal_env(cfg: DictConfig) -> OmniPoseGoalEnv:
    """``omniexp/OmniPoseGoal-v0`` on the world, kinematics, action, episode length and task
    distribution of ``cfg`` (a training env), with :func:`goal_observer`'s sensing and the
    sparse reward at ``trainer.goal_position_tol`` / ``goal_orientation_tol_deg``. The
    state, reward and termination groups are not used: the goal env has its own."""
    observer = goal_observer(cfg)
    try:
        return OmniPoseGoalEnv(
            position_tol=float(cfg.trainer.goal_position_tol),
            orientation_tol_deg=float(cfg.trainer.goal_orientation_tol_deg),
            n_obstacles=observer.sensing.n_obstacles,
            sensing_range=observer.sensing.sensing_range,
            **_env_kwargs(cfg, evaluation=False),
        )
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


#: Keys of the ``agent`` group that configure the loop, not the learner's constructor.
LOOP_KEYS = ("batch_size", "buffer_size", "learning_starts", "noise", "her", "n_step")


def make_agent(cfg: DictConfig, obs_dim: int, act_dim: int) -> TD3:
    """The learner of ``cfg.agent`` (its ``_target_``) with the networks of ``cfg.network``."""
    from omniexp.agents.ddpg import TD3

    n = cfg.network
    agent_cfg = cast(dict[str, Any], OmegaConf.to_container(cfg.agent))
    node = {k: v for k, v in agent_cfg.items() if k not in LOOP_KEYS}
    try:
        agent = instantiate(
            node,
            obs_dim=obs_dim,
            act_dim=act_dim,
            actor_hidden=list(n.actor_hidden),
            critic_hidden=list(n.critic_hidden),
            activation=n.activation,
            critic_layer_norm=bool(OmegaConf.select(n, "critic_layer_norm", default=False)),
        )
    except InstantiationException as exc:
        raise build_error(exc, "agent", node) from exc
    if not isinstance(agent, TD3):  # DDPG is a TD3
        raise ConfigError(f"agent._target_: {node.get('_target_')} is not a DDPG-family agent")
    return agent


def make_noise_from_cfg(cfg: DictConfig, act_dim: int) -> GaussianNoise:
    from omniexp.agents.noise import make_noise

    nz = cfg.agent.noise
    try:
        return make_noise(
            kind=nz.kind,
            act_dim=act_dim,
            sigma0=float(nz.sigma0),
            decay=float(nz.decay),
            decay_unit=nz.decay_unit,
            sigma_min=float(nz.sigma_min),
            theta=float(nz.theta),
        )
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def n_step(cfg: DictConfig) -> int:
    """``agent.n_step`` (1 where the config has none)."""
    return int(OmegaConf.select(cfg, "agent.n_step", default=1))


def make_buffer(cfg: DictConfig, obs_dim: int, act_dim: int) -> ReplayBuffer:
    from omniexp.agents.replay import ReplayBuffer, row_width

    size = int(cfg.agent.buffer_size)
    if size < 1:
        raise ConfigError(f"agent.buffer_size: must be >= 1, got {size}")
    discounts = n_step(cfg) > 1
    check_buffer_memory(size, 4 * row_width(obs_dim, act_dim, discounts))  # float32 rows
    return ReplayBuffer(size, obs_dim, act_dim, discounts=discounts)


def make_settings(cfg: DictConfig) -> TrainerSettings:
    from omniexp.train.trainer import CANDIDATE_ACTORS, FINAL_POLICIES, TrainerSettings

    t, a = cfg.trainer, cfg.agent
    settings = TrainerSettings(
        total_steps=int(t.total_steps),
        learning_starts=int(a.learning_starts),
        batch_size=int(a.batch_size),
        updates_per_step=float(t.updates_per_step),
        eval_interval=int(t.eval_interval),
        checkpoint_interval=int(t.checkpoint_interval),
        log_interval=int(t.log_interval),
        progress=bool(t.progress),
        eval_images=bool(t.eval_images),
        final_policy=str(t.final_policy),
        candidate_actors=tuple(str(a) for a in t.get("candidate_actors", ["online"])),
        eval_episodes=int(t.eval_episodes),
        test_episodes=int(t.test_episodes),
        eval_seed=int(t.eval_seed),
        test_seed=int(t.test_seed),
        goal_position_tol=float(t.goal_position_tol),
        goal_orientation_tol_deg=float(t.goal_orientation_tol_deg),
    )
    if settings.final_policy not in FINAL_POLICIES:
        raise ConfigError(
            f"trainer.final_policy: must be one of {', '.join(FINAL_POLICIES)}, "
            f"got {settings.final_policy!r}"
        )
    actors = settings.candidate_actors
    if not actors or len(set(actors)) != len(actors) or not set(actors) <= set(CANDIDATE_ACTORS):
        raise ConfigError(
            "trainer.candidate_actors: a non-empty list of distinct names from "
            f"{', '.join(CANDIDATE_ACTORS)}, got {list(actors)}"
        )
    checks = {
        "trainer.total_steps": (settings.total_steps, 1),
        "agent.learning_starts": (settings.learning_starts, 0),
        "agent.batch_size": (settings.batch_size, 1),
        "trainer.updates_per_step": (settings.updates_per_step, 0),
        "trainer.eval_interval": (settings.eval_interval, 0),
        "trainer.checkpoint_interval": (settings.checkpoint_interval, 0),
        "trainer.log_interval": (settings.log_interval, 1),
    }
    for key, (value, low) in checks.items():
        if value < low:
            raise ConfigError(f"{key}: must be >= {low}, got {value}")
    # batch <= buffer: config.validate (the command line) and the Trainer (any caller)
    return settings


def make_trainer(cfg: DictConfig, run_dir: Any) -> Trainer:
    """A trainer with everything the config describes: a training env, an env for the
    paper's evaluation episode (always from ``env.start``), one for the validation and test
    sets, the agent, its replay buffer, noise and loop settings."""
    from omniexp.env.tasks import TaskError
    from omniexp.train.hindsight import Hindsight
    from omniexp.train.nstep import NStepReturns
    from omniexp.train.trainer import Trainer

    num_envs = int(cfg.env.get("num_envs", 1))
    env = make_env(cfg)
    eval_env = make_env(cfg, evaluation=True)
    obs_dim = int(env.observation_space.shape[0])  # type: ignore[index]
    act_dim = int(env.action_space.shape[0])  # type: ignore[index]
    settings = make_settings(cfg)
    goals, strategy = int(cfg.agent.her.goals), str(cfg.agent.her.strategy)
    sight = bool(cfg.agent.her.get("line_of_sight", False))
    progress = cfg.reward.get("terms", {}).get("progress") or {}
    # a path progress that pays nothing on a crash reads no distance at the crash pose
    crash = (
        sight and progress.get("distance") == "path" and not progress.get("crash_progress", True)
    )
    clearance = float(progress.get("clearance", 0.0)) if progress.get("distance") == "path" else 0.0
    steps, gamma = n_step(cfg), float(cfg.agent.gamma)
    train_env: OmniPoseEnv | OmniPoseVectorEnv = env
    try:
        returns = NStepReturns(steps, gamma, num_envs) if steps > 1 else None
        hindsight = [
            Hindsight(
                env,
                goals,
                strategy,
                n_step=steps,
                gamma=gamma,
                line_of_sight=sight,
                crash_in_sight=crash,
                sight_clearance=clearance,
            )
        ]
        if num_envs != 1:  # N robots, each with its own episode recorder
            vec = make_vector_env(cfg, num_envs)
            hindsight = [
                Hindsight(
                    r,
                    goals,
                    strategy,
                    track_path=True,
                    n_step=steps,
                    gamma=gamma,
                    line_of_sight=sight,
                    crash_in_sight=crash,
                    sight_clearance=clearance,
                )
                for r in vec.robots
            ]
            train_env = vec
        return Trainer(
            env=train_env,
            eval_env=eval_env,
            agent=make_agent(cfg, obs_dim, act_dim),
            buffer=make_buffer(cfg, obs_dim, act_dim),
            noise=make_noise_from_cfg(cfg, act_dim),
            settings=settings,
            run_dir=run_dir,
            seed=int(cfg.seed),
            protocol_env=make_env(cfg, evaluation=True),
            hindsight=hindsight,
            nstep=returns,
        )
    except (TaskError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(str(exc)) from exc


class ValidateFirst(Callback):
    """``hydra.callbacks``: a single run's config is checked (:func:`validate`) and its env
    built (:func:`make_env`: the task distribution's, world's and terms' own checks) before
    Hydra creates the run folder, so a bad value prints one ``error:`` line, exits 2 and
    leaves no empty folder behind. Hydra turns a callback's exceptions into warnings, hence
    the exit here; anything else this check cannot judge is left to the run, which checks
    again. A sweep's jobs are checked in their own folders, where a failure is recorded."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        task_cfg = copy.deepcopy(config)  # what the task function gets: no hydra node
        with read_write(task_cfg), open_dict(task_cfg):
            del task_cfg["hydra"]
        try:
            validate(task_cfg)
            make_env(task_cfg).close()  # built, never reset: no episode is drawn
        except ConfigError as exc:
            print(f"error: {error_line(exc)}", file=sys.stderr)
            raise SystemExit(2) from None
        except Exception:  # e.g. a ${hydra:...} value, resolvable only inside the run
            return
