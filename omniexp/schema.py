"""Structured-config schemas: one dataclass per config group, stored in Hydra's ConfigStore.

Each YAML option names its group's schema first in its defaults list (``defaults: [base_env,
_self_]``), so OmegaConf rejects unknown keys and values of the wrong type while composing.
Values live in the YAML files (``MISSING`` here); value ranges are checked by
:func:`omniexp.config.validate`. Pluggable ``_target_`` nodes (reward terms, termination rules)
stay free-form: their constructors check their own arguments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class KinematicsConfig:
    """Eq. 1-2: wheel radius R and body radius L [m], wheel placement [deg], wheel limit [rad/s]."""

    variant: str = MISSING
    wheel_radius: float = MISSING
    body_radius: float = MISSING
    wheel_angles_deg: list[float] = MISSING
    wheel_limit: float = MISSING


@dataclass
class ObstaclesConfig:
    """``count`` circles with diameters in ``diameter_range`` [m], or an ``explicit`` layout."""

    count: int = MISSING
    diameter_range: list[float] = MISSING
    layout_seed: int = MISSING
    clearance: float = MISSING
    explicit: list[Any] | None = None  # [[x, y, radius], ...]; checked by validate()


@dataclass
class TaskConfig:
    """Each episode's layout, start and target: ``fixed`` (the configured ones) or ``random``
    (omniexp/env/tasks.py); distances [m]."""

    start: str = "fixed"
    target: str = "fixed"
    layout: str = "fixed"
    min_target_distance: float = 1.0
    pose_margin: float = 0.2
    obstacle_curriculum_episodes: int = 0  # > 0: random layouts grow from 0 to all obstacles
    distance_curriculum_episodes: int = 0  # > 0: start-target distance bound grows to the map's
    curriculum_start_distance: float = 2.0  # the bound [m] at the first training episode
    tight_fraction: float = 0.0  # share of training tasks with an end near an obstacle or edge
    tight_margin: float = 0.25  # [m] how near (> pose_margin)


@dataclass
class SafetyFilterConfig:
    """``env.safety_filter``: the barrier filter between the actor and the wheels
    (omniexp/env/safety.py), off by default."""

    enabled: bool = False
    margin: float = 0.02  # m kept from obstacles and walls
    rate: float = 0.3  # share of a gap the robot may close in one step, in (0, 1]


@dataclass
class EnvConfig:
    """The world: step [s], map size [m], start/target (x [m], y [m], theta [deg]), d0 [m]."""

    dt: float = MISSING
    width: float = MISSING
    height: float = MISSING
    start: list[float] = MISSING
    target: list[float] = MISSING
    d0: float = MISSING
    max_episode_steps: int = MISSING
    random_start_prob: float = 0.0  # exploring starts for training episodes (not the paper)
    num_envs: int = 1  # robots trained at once (OmniPoseVectorEnv); steps count robot-steps
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig)
    obstacles: ObstaclesConfig = field(default_factory=ObstaclesConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    safety_filter: SafetyFilterConfig = field(default_factory=SafetyFilterConfig)


@dataclass
class StateConfig:
    """A state definition class (``_target_``) and whether it scales entries to [-1, 1]."""

    _target_: str = MISSING
    normalize: bool = False


@dataclass
class GoalStateConfig(StateConfig):
    """A target-relative state; optional fine features tanh(offset / scale) (0 = off)."""

    fine_position_scale: float = 0.0
    fine_orientation_scale_deg: float = 0.0


@dataclass
class ObstacleStateConfig(GoalStateConfig):
    """A state that senses the nearest obstacles: how many, and the range [m]; and, with
    ``sense_walls``, the nearest edge of the map; with ``path_direction``, the direction and
    detour of the shortest collision-free path to the target (grid ``path_resolution`` [m]);
    with ``sense_ahead``, the clearance along the straight line towards the target."""

    n_obstacles: int = 2
    sensing_range: float = 2.0
    sense_walls: bool = False
    path_direction: bool = False
    path_resolution: float = 0.1
    sense_ahead: bool = False


@dataclass
class ActionConfig:
    """An action definition class without options."""

    _target_: str = MISSING


@dataclass
class WheelSpeedsActionConfig(ActionConfig):
    """The paper's wheel speeds; ``power``: wheel speed = limit * sign(a) |a|^power (1: the
    paper)."""

    power: float = MISSING


@dataclass
class HeadingActionConfig(ActionConfig):
    """The previous method's heading action: a fixed step [m] per control step."""

    step_length: float = MISSING


@dataclass
class RewardConfig:
    """Table 4's coefficients and the terms built from them (name -> ``_target_`` node)."""

    scale: float = MISSING
    r1: float = MISSING
    r2: float = MISSING
    k3: float = MISSING
    cap: float = MISSING
    k4: float = MISSING
    k5: float = MISSING
    k6: float = MISSING
    terms: dict[str, Any] = field(default_factory=dict)


@dataclass
class ShapedRewardConfig:
    """``reward=shaped`` (not the paper): collision / leaving penalties, progress and log-progress
    weights, small distance / orientation penalties, a bonus on reaching the pose within the
    tolerances [m, deg], and the terms built from them (name -> ``_target_`` node)."""

    scale: float = MISSING
    r1: float = MISSING
    r2: float = MISSING
    k_d: float = MISSING
    k_theta: float = MISSING
    k4: float = MISSING
    k5: float = MISSING
    k6: float = MISSING
    k_logd: float = MISSING
    k_logtheta: float = MISSING
    bonus: float = MISSING
    position_tol: float = MISSING
    orientation_tol_deg: float = MISSING
    terms: dict[str, Any] = field(default_factory=dict)


@dataclass
class TerminationConfig:
    """Episode-ending rules (name -> ``_target_`` node)."""

    rules: dict[str, Any] = field(default_factory=dict)


#: The values ``network.activation`` accepts: the keys of
#: :data:`omniexp.agents.networks.ACTIVATIONS`, here without importing torch (a test checks
#: they agree).
ACTIVATION_NAMES: tuple[str, ...] = ("tanh", "relu", "elu", "silu", "identity")


@dataclass
class NetworkConfig:
    """Hidden layer widths of actor and critic and their activation; ``critic_layer_norm``:
    a LayerNorm before each hidden activation of the critics (not in populations)."""

    actor_hidden: list[int] = MISSING
    critic_hidden: list[int] = MISSING
    activation: str = MISSING
    critic_layer_norm: bool = False


@dataclass
class NoiseConfig:
    """Exploration noise sigma0 * decay^n (normalised action units), floored at sigma_min."""

    kind: str = MISSING
    sigma0: float = MISSING
    decay: float = MISSING
    decay_unit: str = MISSING
    sigma_min: float = MISSING
    theta: float = MISSING


@dataclass
class HerConfig:
    """Hindsight relabelling (omniexp/train/hindsight.py): copies per transition, 0 = off."""

    goals: int = 0
    strategy: str = "future"  # future | final
    line_of_sight: bool = False  # only targets in straight sight of the copy's poses


@dataclass
class AgentConfig:
    """DDPG (Table 3): learner constructor arguments plus the loop's buffer/batch/noise."""

    _target_: str = MISSING
    actor_lr: float = MISSING
    critic_lr: float = MISSING
    gamma: float = MISSING
    tau: float = MISSING
    target_update_interval: int = MISSING
    grad_clip: float | None = None
    backend: str = "manual"  # manual (hand-written backward, fast) | autograd; same numbers
    caps_temporal: float = 0.0  # CAPS smoothness weights in the actor loss (0 = off)
    caps_spatial: float = 0.0
    caps_sigma: float = 0.05  # spatial term's observation noise (normalised units)
    preactivation_penalty: float = 0.0  # lambda of lambda mean(u^2), u the actor's pre-tanh
    search_samples: int = 0  # the critic's search as the actor's target (0 = off)
    search_states: int = 64  # batch states searched per actor update
    search_margin: float = 1.0  # Q gap above which the best candidate is the target
    search_weight: float = 5.0  # weight of |mu(s) - a*|^2 in the actor loss
    batch_size: int = MISSING
    buffer_size: int = MISSING
    learning_starts: int = MISSING
    n_step: int = 1  # steps per return (omniexp/train/nstep.py); 1: one-step targets
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    her: HerConfig = field(default_factory=HerConfig)


@dataclass
class TD3Config(AgentConfig):
    """TD3's extra arguments (normalised action units; delay in critic updates)."""

    policy_noise: float = MISSING
    noise_clip: float = MISSING
    policy_delay: int = MISSING


@dataclass
class SACConfig(AgentConfig):
    """SAC's extra arguments (omniexp/agents/sac.py): the temperature and its tuning."""

    ent_coef: float = 1.0  # alpha: its start value with auto_entropy, else fixed
    auto_entropy: bool = True
    target_entropy: float | None = None  # [nats]; null: -act_dim


@dataclass
class TrainerConfig:
    """The training loop: budgets and intervals in env steps, and run-control switches."""

    total_steps: int = MISSING
    updates_per_step: float = MISSING  # a ratio: 0.25 = one update per 4 env steps
    eval_interval: int = MISSING
    checkpoint_interval: int = MISSING
    log_interval: int = MISSING
    resume: bool = MISSING
    skip_done: bool = MISSING
    overwrite: bool = False
    objective: str = MISSING
    torch_threads: int = MISSING
    progress: bool = MISSING
    eval_images: bool = MISSING
    final_policy: str = "last"
    # the shipped policy is chosen among these on validation: online, target (Polyak average)
    candidate_actors: list[str] = field(default_factory=lambda: ["online"])
    eval_episodes: int = 20  # validation episodes per evaluation (selection reads only these)
    test_episodes: int = 100  # test episodes at the end of the run (metrics.json test_*)
    eval_seed: int = 1  # seed of the validation episodes
    test_seed: int = 2  # seed of the test episodes
    goal_position_tol: float = 0.02  # m: "within goal" for the *_within_goal_rate figures
    goal_orientation_tol_deg: float = 1.0  # deg


@dataclass
class AblationConfig:
    """Which row of the ablation table a run is (``conf/ablation/``): the step number and the
    step's option name. What the step changes is not written down: the report computes it from
    the resolved configs (``omniexp.report.ablation.change_label``)."""

    step: int = MISSING
    name: str = MISSING


@dataclass
class RunConfig:
    """The primary config: the seed; each group is typed by its own schema."""

    seed: int = MISSING
    env: Any = MISSING
    state: Any = MISSING
    action: Any = MISSING
    reward: Any = MISSING
    termination: Any = MISSING
    network: Any = MISSING
    agent: Any = MISSING
    trainer: Any = MISSING
    ablation: AblationConfig | None = None  # set by an ablation=<step> option only


#: (group, name, schema) as stored in the ConfigStore.
SCHEMAS: tuple[tuple[str | None, str, type], ...] = (
    (None, "base_config", RunConfig),
    ("env", "base_env", EnvConfig),
    ("state", "base_state", StateConfig),
    ("state", "base_goal_state", GoalStateConfig),
    ("state", "base_obstacle_state", ObstacleStateConfig),
    ("action", "base_action", ActionConfig),
    ("action", "base_wheel_speeds", WheelSpeedsActionConfig),
    ("action", "base_heading", HeadingActionConfig),
    ("reward", "base_reward", RewardConfig),
    ("reward", "base_shaped_reward", ShapedRewardConfig),
    ("termination", "base_termination", TerminationConfig),
    ("network", "base_network", NetworkConfig),
    ("agent", "base_ddpg", AgentConfig),
    ("agent", "base_td3", TD3Config),
    ("agent", "base_sac", SACConfig),
    ("trainer", "base_trainer", TrainerConfig),
)


def store_schemas() -> None:
    """Store every schema in Hydra's ConfigStore (idempotent: a re-store replaces the node)."""
    cs = ConfigStore.instance()
    for group, name, node in SCHEMAS:
        cs.store(group=group, name=name, node=node, provider="omniexp")
