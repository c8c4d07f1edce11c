"""Config helpers: OmegaConf resolvers, schema registration, and the value checks
:func:`validate` runs before any work starts.

Torch-free (as are the modules it imports), so a bad config is reported without loading the
training stack.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import math
import os
from collections.abc import Callable
from typing import Any, get_args

from hydra.errors import MissingConfigException, OverrideParseException
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

from omniexp.errors import ConfigError
from omniexp.schema import ACTIVATION_NAMES, store_schemas
from omniexp.sim.kinematics import Variant

#: metrics.json keys a run can return as its objective (``trainer.objective``).
OBJECTIVES = (
    "final_position_error",
    "min_distance",
    "orientation_error_deg",
    "success",
    "collision",
    "out_of_map",
    "episode_length",
    "path_length",
    "wheel_speed_change",
    "return",
    "q_start",
    "wall_time_s",
    "steps_per_second",
)


#: Longest job folder name kept verbatim [bytes]; file systems refuse components > 255.
MAX_JOB_DIR_NAME = 200


def job_dir(override_dirname: str, seed: object) -> str:
    """Sweep job folder: ``<overrides except seed>/seed=<seed>`` (``base/seed=..`` if none).

    A name longer than :data:`MAX_JOB_DIR_NAME` bytes is cut and ends in a hash of the whole
    name, so that distinct configurations keep distinct folders; the full overrides are in
    each run's ``.hydra/overrides.yaml``, which is what the report reads.
    """
    name = override_dirname.replace("/", "_") or "base"
    if len(name.encode()) > MAX_JOB_DIR_NAME:
        digest = hashlib.sha1(name.encode()).hexdigest()[:12]
        head = name.encode()[: MAX_JOB_DIR_NAME - 13].decode(errors="ignore")
        name = f"{head}~{digest}"
    return f"{name}/seed={seed}"


def register_resolvers() -> None:
    """Register omniexp's OmegaConf resolvers and its config schemas (idempotent)."""
    if not OmegaConf.has_resolver("omniexp_job_dir"):
        OmegaConf.register_new_resolver("omniexp_job_dir", job_dir)
    store_schemas()


# -- value rules: (key, predicate, what is allowed) ------------------------------------------


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _gt(low: float) -> Callable[[Any], bool]:
    return lambda v: _is_num(v) and v > low


def _ge(low: float) -> Callable[[Any], bool]:
    return lambda v: _is_num(v) and v >= low


def _int_ge(low: int) -> Callable[[Any], bool]:
    return lambda v: _is_int(v) and v >= low


def _int_in(low: int, high: int) -> Callable[[Any], bool]:
    return lambda v: _is_int(v) and low <= v <= high


def _unit(v: Any) -> bool:
    return _is_num(v) and 0 < v <= 1


def _one_of(*choices: str) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: v in choices), "one of " + ", ".join(choices)


_VARIANT = _one_of(*get_args(Variant))
_ACTIVATION = _one_of(*ACTIVATION_NAMES)
_NOISE_KIND = _one_of("gaussian", "ou")
_BACKEND = _one_of("manual", "autograd")
_DECAY_UNIT = _one_of("episode", "step")
_OBJECTIVE = _one_of(*OBJECTIVES)
_PART = _one_of("fixed", "random")
_HER_STRATEGY = _one_of("future", "final")  # omniexp.train.hindsight.STRATEGIES

#: Largest seed numpy's and torch's generators all accept (numpy's legacy seed is 32-bit).
MAX_SEED = 2**32 - 1
#: More torch threads than this oversubscribes the machine (and very many crash torch).
MAX_TORCH_THREADS = 4 * (os.cpu_count() or 1)

#: Checked when the key is present (TD3's keys only exist with agent=td3).
RULES: tuple[tuple[str, Callable[[Any], bool], str], ...] = (
    ("seed", _int_in(0, MAX_SEED), f"an integer in [0, {MAX_SEED}]"),
    ("env.dt", _gt(0), "> 0 (seconds)"),
    ("env.width", _gt(0), "> 0 (metres)"),
    ("env.height", _gt(0), "> 0 (metres)"),
    ("env.d0", _gt(0), "> 0 (metres)"),
    ("env.max_episode_steps", _int_ge(1), "an integer >= 1"),
    ("env.random_start_prob", lambda v: _is_num(v) and 0 <= v <= 1, "in [0, 1]"),
    ("env.num_envs", _int_ge(1), "an integer >= 1 (robots trained at once)"),
    ("env.safety_filter.margin", _ge(0), ">= 0 (metres)"),
    ("env.safety_filter.rate", lambda v: _is_num(v) and 0 < v <= 1, "in (0, 1]"),
    ("env.kinematics.variant", *_VARIANT),
    ("env.kinematics.wheel_radius", _gt(0), "> 0 (metres)"),
    ("env.kinematics.body_radius", _gt(0), "> 0 (metres)"),
    ("env.kinematics.wheel_limit", _gt(0), "> 0 (rad/s)"),
    ("env.obstacles.count", _int_ge(0), "an integer >= 0"),
    ("env.obstacles.layout_seed", _int_in(0, MAX_SEED), f"an integer in [0, {MAX_SEED}]"),
    ("env.obstacles.clearance", _ge(0), ">= 0 (metres)"),
    ("env.task.start", *_PART),
    ("env.task.target", *_PART),
    ("env.task.layout", *_PART),
    ("env.task.min_target_distance", _ge(0), ">= 0 (metres)"),
    ("env.task.pose_margin", _ge(0), ">= 0 (metres)"),
    ("env.task.obstacle_curriculum_episodes", _int_ge(0), "an integer >= 0 (0: off)"),
    ("env.task.distance_curriculum_episodes", _int_ge(0), "an integer >= 0 (0: off)"),
    ("env.task.curriculum_start_distance", _gt(0), "> 0 (metres)"),
    ("env.task.tight_fraction", lambda v: _is_num(v) and 0 <= v <= 1, "in [0, 1] (0: off)"),
    ("env.task.tight_margin", _gt(0), "> 0 (metres)"),
    ("state.path_resolution", _gt(0), "> 0 (metres)"),
    ("action.power", _gt(0), "> 0 (wheel speed = limit * sign(a) |a|^power; 1: the paper)"),
    ("reward.scale", _gt(0), "> 0"),
    ("reward.r1", lambda v: _is_num(v) and v <= 0, "<= 0 (a penalty)"),
    ("reward.r2", lambda v: _is_num(v) and v <= 0, "<= 0 (a penalty)"),
    ("reward.k3", _ge(0), ">= 0"),
    ("reward.cap", _ge(0), ">= 0"),
    ("reward.k4", _ge(0), ">= 0"),
    ("reward.k5", _ge(0), ">= 0"),
    ("reward.k6", _ge(0), ">= 0"),
    ("network.activation", *_ACTIVATION),
    ("agent.actor_lr", _gt(0), "> 0"),
    ("agent.critic_lr", _gt(0), "> 0"),
    ("agent.gamma", _unit, "in (0, 1]"),
    ("agent.tau", _unit, "in (0, 1]"),
    ("agent.target_update_interval", _int_ge(1), "an integer >= 1"),
    ("agent.backend", *_BACKEND),
    ("agent.grad_clip", lambda v: v is None or (_is_num(v) and v > 0), "null or > 0"),
    ("agent.batch_size", _int_ge(1), "an integer >= 1"),
    ("agent.buffer_size", _int_ge(1), "an integer >= 1"),
    ("agent.learning_starts", _int_ge(0), "an integer >= 0"),
    ("agent.policy_noise", _ge(0), ">= 0"),
    ("agent.noise_clip", _ge(0), ">= 0"),
    ("agent.policy_delay", _int_ge(1), "an integer >= 1"),
    ("agent.caps_temporal", _ge(0), ">= 0 (0: off)"),
    ("agent.caps_spatial", _ge(0), ">= 0 (0: off)"),
    ("agent.caps_sigma", _ge(0), ">= 0"),
    ("agent.preactivation_penalty", _ge(0), ">= 0 (0: off)"),
    ("agent.search_samples", lambda v: _int_ge(0)(v) and v != 1, "0 (off) or an integer >= 2"),
    ("agent.search_states", _int_ge(1), "an integer >= 1"),
    ("agent.search_margin", _ge(0), ">= 0"),
    ("agent.search_weight", _gt(0), "> 0"),
    ("agent.ent_coef", _gt(0), "> 0 (SAC's temperature alpha)"),
    ("agent.target_entropy", lambda v: v is None or _is_num(v), "null or a number (nats)"),
    ("agent.n_step", _int_ge(1), "an integer >= 1 (1: one-step targets)"),
    ("agent.her.goals", _int_ge(0), "an integer >= 0 (0: off)"),
    ("agent.her.strategy", *_HER_STRATEGY),
    ("agent.noise.kind", *_NOISE_KIND),
    ("agent.noise.sigma0", _ge(0), ">= 0"),
    ("agent.noise.decay", _unit, "in (0, 1]"),
    ("agent.noise.decay_unit", *_DECAY_UNIT),
    ("agent.noise.sigma_min", _ge(0), ">= 0"),
    ("agent.noise.theta", _ge(0), ">= 0"),
    ("trainer.total_steps", _int_ge(1), "an integer >= 1"),
    ("trainer.updates_per_step", _ge(0), ">= 0 (updates per env step; 0.25: one per 4 steps)"),
    ("trainer.eval_interval", _int_ge(0), "an integer >= 0 (0: only at the end)"),
    ("trainer.checkpoint_interval", _int_ge(0), "an integer >= 0 (0: only at the end)"),
    ("trainer.log_interval", _int_ge(1), "an integer >= 1"),
    (
        "trainer.torch_threads",
        _int_in(1, MAX_TORCH_THREADS),
        f"an integer in [1, {MAX_TORCH_THREADS}] (4 x this machine's {os.cpu_count()} CPUs)",
    ),
    ("trainer.objective", *_OBJECTIVE),
    ("trainer.eval_episodes", _int_ge(0), "an integer >= 0 (0: no validation set)"),
    ("trainer.test_episodes", _int_ge(0), "an integer >= 0 (0: no test set)"),
    ("trainer.eval_seed", _int_ge(0), "an integer >= 0"),
    ("trainer.test_seed", _int_ge(0), "an integer >= 0"),
    ("trainer.goal_position_tol", _gt(0), "> 0 (metres)"),
    ("trainer.goal_orientation_tol_deg", _gt(0), "> 0 (degrees)"),
)

_ABSENT = object()

#: agents that explore by sampling their policy, not with ``agent.noise``
STOCHASTIC_AGENTS = ("omniexp.agents.sac.SAC",)


def _fail(key: str, allowed: str, value: Any) -> ConfigError:
    return ConfigError(f"{key}: must be {allowed}, got {value!r}")


def _plain(value: Any) -> Any:
    if isinstance(value, DictConfig | ListConfig):
        return OmegaConf.to_container(value, resolve=True)
    return value


def _check_known_keys(node: DictConfig, prefix: str = "") -> None:
    """Reject keys a schema does not declare (``+env.foo=1`` bypasses OmegaConf's struct)."""
    kind = OmegaConf.get_type(node)
    if kind is not None and dataclasses.is_dataclass(kind):
        allowed = [f.name for f in dataclasses.fields(kind)]
        for key in map(str, node):
            if key not in allowed:
                raise ConfigError(f"{prefix}{key}: unknown key; allowed: {', '.join(allowed)}")
    for key in map(str, node):
        child = node[key]
        if isinstance(child, DictConfig):
            _check_known_keys(child, f"{prefix}{key}.")


def _check_pose(cfg: DictConfig, key: str) -> None:
    width, height = cfg.env.width, cfg.env.height
    pose = _plain(OmegaConf.select(cfg, key))
    allowed = f"[x, y, theta_deg] with 0 < x < {width} and 0 < y < {height}"
    if not (isinstance(pose, list) and len(pose) == 3 and all(_is_num(v) for v in pose)):
        raise _fail(key, allowed, pose)
    if not (0 < pose[0] < width and 0 < pose[1] < height):
        raise _fail(key, allowed + " (inside the map)", pose)


def _check_lists(cfg: DictConfig) -> None:
    angles = _plain(cfg.env.kinematics.wheel_angles_deg)
    if not (len(angles) == 3 and all(_is_num(a) for a in angles)):
        raise _fail("env.kinematics.wheel_angles_deg", "three angles in degrees", angles)
    low_high = _plain(cfg.env.obstacles.diameter_range)
    if not (len(low_high) == 2 and all(_is_num(v) for v in low_high)) or not (
        0 < low_high[0] <= low_high[1]
    ):
        raise _fail("env.obstacles.diameter_range", "[low, high] with 0 < low <= high", low_high)
    explicit = _plain(cfg.env.obstacles.get("explicit"))
    if explicit is not None and not all(
        isinstance(o, list) and len(o) == 3 and all(_is_num(v) for v in o) and o[2] > 0
        for o in explicit
    ):
        raise _fail("env.obstacles.explicit", "null or a list of [x, y, radius > 0]", explicit)
    for key in ("network.actor_hidden", "network.critic_hidden"):
        widths = _plain(OmegaConf.select(cfg, key))
        if not all(_is_int(w) and w >= 1 for w in widths):
            raise _fail(key, "a list of layer widths >= 1", widths)


def validate(cfg: DictConfig) -> None:
    """Check every value range and cross-key constraint of a composed run config.

    Types and key names are already enforced by the schemas while composing; this adds the
    ranges (``env.dt > 0``, ``0 < agent.gamma <= 1``, ...), start and target inside the map,
    ``agent.batch_size <= agent.buffer_size`` and keys added with ``+`` that no schema knows.

    Raises:
        ConfigError: one line ``key: must be <allowed>, got <value>``.
    """
    _check_known_keys(cfg)
    for key, ok, allowed in RULES:
        value = OmegaConf.select(cfg, key, default=_ABSENT)
        if value is not _ABSENT and not ok(value):
            raise _fail(key, allowed, _plain(value))
    _check_pose(cfg, "env.start")
    _check_pose(cfg, "env.target")
    _check_lists(cfg)
    if cfg.agent.batch_size > cfg.agent.buffer_size:
        raise _fail(
            "agent.batch_size",
            f"<= agent.buffer_size ({cfg.agent.buffer_size})",
            cfg.agent.batch_size,
        )
    if cfg.agent.get("_target_") in STOCHASTIC_AGENTS:
        for key in ("sigma0", "sigma_min"):
            if OmegaConf.select(cfg, f"agent.noise.{key}", default=0.0) != 0:
                raise _fail(
                    f"agent.noise.{key}",
                    f"0 with {cfg.agent._target_} (it explores by sampling its policy)",
                    _plain(cfg.agent.noise[key]),
                )
    her = cfg.agent.get("her") or {}
    if (
        cfg.state.get("path_direction", False)
        and her.get("goals", 0) > 0
        and not her.get("line_of_sight", False)
    ):
        raise _fail(
            "agent.her.line_of_sight",
            "true with state.path_direction=true and agent.her.goals > 0 (a relabelled target "
            "out of sight would need a path distance field per copy)",
            False,
        )


def error_line(exc: BaseException) -> str:
    """One line for a user error from composing or validating a config: names the key, the
    bad value and what is allowed where the error carries them."""
    if isinstance(exc, MissingConfigException) and exc.missing_cfg_file and exc.options:
        group, _, name = exc.missing_cfg_file.rpartition("/")
        options = [o for o in exc.options if not o.startswith("base_")]
        return f"{group}: unknown option {name!r}; allowed: {', '.join(options)}"
    if isinstance(exc, OverrideParseException):
        return f"cannot parse override {exc.override!r}: {exc.message.strip().splitlines()[0]}"
    cause = exc if isinstance(exc, OmegaConfBaseException) else exc.__cause__
    if isinstance(cause, OmegaConfBaseException) and getattr(cause, "full_key", None):
        message = str(getattr(cause, "msg", None) or cause).strip().splitlines()[0]
        kind = getattr(cause, "object_type", None)
        if isinstance(cause, ConfigAttributeError | ConfigKeyError) and dataclasses.is_dataclass(
            kind
        ):
            allowed = ", ".join(f.name for f in dataclasses.fields(kind))
            return f"{cause.full_key}: unknown key; allowed: {allowed}"
        return f"{cause.full_key}: {message}"
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return " ".join(lines) if lines else type(exc).__name__


def _source_key(node: Any, key: str, leaf: str) -> str:
    """The key the user set for argument ``leaf`` of the node at ``key``: the node's own
    ``key.leaf``, or the key its value interpolates (``k6: ${reward.k6}`` -> ``reward.k6``)."""
    raw = OmegaConf.to_container(node, resolve=False) if isinstance(node, DictConfig) else node
    value = raw.get(leaf) if isinstance(raw, dict) else None
    if isinstance(value, str) and value.startswith("${") and value.endswith("}"):
        inner = value[2:-1].strip()
        if inner.replace(".", "").replace("_", "").isalnum():
            return inner
    return f"{key}.{leaf}"


def _numeric_parameters(target: Any) -> set[str]:
    try:
        params = inspect.signature(target).parameters.values()
    except (TypeError, ValueError):
        return set()
    numeric = ("float", "int", "float | None", "int | None")
    return {
        p.name for p in params if str(p.annotation) in numeric or type(p.default) in (int, float)
    }


def _one_line(exc: BaseException) -> str:
    text = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def build_error(exc: BaseException, key: str, node: Any) -> ConfigError:
    """One complete line for a ``_target_`` node at ``key`` that Hydra could not instantiate.

    A constructor's own range check (``ValueError: k6: must be >= 0``) is reported under the
    key the user set (the node's argument, or the key it interpolates); a text where a number
    is expected under that argument; Hydra's blocklist under ``key._target_``; anything else
    with every line of Hydra's message joined (they are cut mid-sentence otherwise).
    """
    get = node.get if isinstance(node, dict | DictConfig) else (lambda _k, _d=None: _d)
    target = get("_target_")
    cause = exc.__cause__
    if isinstance(cause, ValueError) and not isinstance(cause, OmegaConfBaseException):
        message = str(cause).strip().splitlines()[0] if str(cause).strip() else repr(cause)
        named, sep, rest = message.partition(": ")
        leaf = named.rsplit(".", 1)[-1]
        if sep and " " not in named and get(leaf) is not None:
            return ConfigError(f"{_source_key(node, key, leaf)}: {rest}")
    lines = [
        line.strip()
        for line in str(exc).splitlines()
        if line.strip() and not line.startswith("full_key:")
    ]
    text = " ".join(lines)
    if "blocklisted" in text:
        return ConfigError(
            f"{key}._target_: {target!r} is refused: Hydra does not instantiate targets that "
            "can run commands; name an omniexp class"
        )
    if isinstance(cause, TypeError | ValueError):
        try:
            from hydra._internal.utils import _locate

            numeric = _numeric_parameters(_locate(str(target)))
        except Exception:
            numeric = set()
        for name in sorted(numeric):
            value = get(name)
            if isinstance(value, str):
                return ConfigError(
                    f"{_source_key(node, key, name)}: must be a number, got {value!r}"
                )
        return ConfigError(f"{key}: cannot build {target!r}: {_one_line(cause)}")
    return ConfigError(f"{key}: cannot build {target!r}: {text}")


def physical_memory() -> int | None:
    """This machine's physical memory [bytes], ``None`` where the OS does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def check_buffer_memory(size: int, row_bytes: int) -> None:
    """Refuse a replay buffer of ``size`` rows of ``row_bytes`` that does not fit in half the
    physical memory (a checkpoint holds a second copy of it).

    Raises:
        ConfigError: naming ``agent.buffer_size``, the bytes it needs and the largest allowed.
    """
    memory = physical_memory()
    if memory is None:
        return
    need, limit = size * row_bytes, memory // 2
    if need > limit:
        raise ConfigError(
            f"agent.buffer_size: {size} transitions need {need} bytes ({need / 2**30:.1f} GiB); "
            f"at most {limit // row_bytes} fit in half of this machine's {memory} bytes of "
            "memory (a checkpoint holds a copy)"
        )
