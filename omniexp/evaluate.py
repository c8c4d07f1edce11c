"""The test protocol from outside a run.

``python -m omniexp.evaluate RUN_DIR... [--policy best|last|last_target] [--episodes N]
[--layouts A:B] [--seed S] [--controller reference] [--episodes-from RUN] [--paper-episode]
[--critic-search M] [--safety-filter [--safety-margin M] [--safety-rate G] | --no-safety-filter]
[--out PATH]
[--draw-failures DIR]``

``python -m omniexp.evaluate [RUN_DIR | CONFIG.yaml] --sb3 MODEL.zip [...]``

Rebuilds each run's env from its ``resolved_config.yaml`` and drives a policy greedily (no
noise) on a set of test episodes (omniexp/env/tasks.py):

- by default the run's own test set: its task distribution, ``trainer.test_episodes``
  episodes drawn with ``trainer.test_seed``, so the run's ``metrics.json`` ``test_*`` figures
  are reproduced;
- ``--episodes-from RUN``: another run's (or config YAML's) test set, in its env (map,
  obstacles, task, step limit), e.g. an ``any_pose`` policy on the paper's map; written to
  ``evaluation_on_<that run>.json``;
- ``--layouts A:B``: ``--episodes`` episodes spread evenly over the random-layout
  generator's layouts ``A`` .. ``B-1``, with random free starts and targets drawn from
  ``--seed``;
- ``--paper-episode``: the one episode the config fixes (``env.start``, ``env.target``,
  ``env.layout_seed``: the paper's episode of Tables 5 and 6, which a run reports in
  ``metrics.json`` beside its test set), in neither set; with ``--episodes-from`` that run's
  episode, e.g. an ``any_pose`` policy on one of Table 6's targets. Written to
  ``evaluation_paper_episode[_on_<that run>].json``.

``--policy`` is the run's shipped policy by default, the one its ``test_*`` figures are of
(:func:`shipped_policy`: ``best`` for a ``trainer.final_policy=best`` run, else ``last`` or,
where the run shipped its target actor, ``last_target``); ``last_target`` is the last
checkpoint's target actor (the Polyak average of the online actor,
``trainer.candidate_actors``).
``--critic-search M`` acts with the run's critic's best of the policy's action and M random
candidates around and beside it (:class:`omniexp.agents.search.CriticSearch`: one step of
policy improvement, deterministic; TD3 / DDPG), the critic from ``checkpoints/last.pt`` or
from an :data:`ACTORS_FILE` that holds it; the policy is recorded as
``<policy>+critic_search<M>`` and the default file is ``evaluation_critic_search.json``.
``--safety-filter`` puts :class:`omniexp.env.safety.SafetyFilter` into the evaluation env, so
whatever acts (policy, critic search, SB3 model or reference controller) passes it: the
closest action that closes at most ``--safety-rate`` of any gap to an obstacle or wall in
one step, keeping ``--safety-margin`` m; recorded as ``<policy>+safety_filter`` with the
count of changed actions, default file ``evaluation[_reference]_safety_filter.json``. A run
trained with ``env.safety_filter.enabled`` is evaluated with its own filter by default;
``--no-safety-filter`` takes it out (``evaluation[_reference]_no_safety_filter.json``).
An *ensemble folder* (``python -m omniexp.ensemble OUT RUN...``: several runs, e.g. one
configuration's training seeds) is evaluated like a run folder, its policy the members'
vote (:class:`omniexp.agents.search.CriticVote`: each member's actor proposes, the mean of
the members' critics picks; recorded as ``ensemble<K>:<policy>`` with its ``members``).
``--controller reference`` drives the classical reference controller
(omniexp/controllers/reference.py, the floor) on exactly the same episodes instead, ending
on collision, leaving the map or the pose within 0.005 m and 0.5 deg.

``--draw-failures DIR`` replays every episode that did not end within the goal (greedy policy
and env are deterministic: the same episode) and draws its layout, start, target and path
into ``DIR/<run>_episode<NNN>.png`` (NNN: the episode's index in the set), for seeing where
and how a policy fails.

A Stable-Baselines3 model trained on ``omniexp/OmniPoseGoal-v0`` (``benchmarks/peer_sb3.py``)
is judged on the same episodes, in the same env, by the same rules:

- a *peer folder* (``resolved_config.yaml`` + ``model.zip``, no ``checkpoints/``: what
  ``benchmarks/peer_sb3.py --out`` writes) is evaluated like a run folder, its ``model.zip``
  being its policy;
- ``--sb3 MODEL.zip`` evaluates that model on the episodes of the one run folder or config
  YAML given (default: the model's folder), and writes beside the model.

The test episodes run in the config's own evaluation env (``make_env``: its terminations,
e.g. ``pose_reached``, and ``env.max_episode_steps``), exactly as for omniexp's policies;
the model is driven greedily (``predict(..., deterministic=True)``) on the goal env's dict
observation of that env's state (:class:`~omniexp.env.goal_env.GoalObserver`, the sensing of
``state.n_obstacles`` / ``state.sensing_range``). The algorithm (SAC, TD3, ...) is read from
the model file; models trained behind ``VecNormalize`` are not supported. SB3 unpickles
parts of a model file when loading it: evaluate only models you trust.

Per run it writes ``evaluation.json`` (``evaluation_reference.json`` for the controller, so
the two never overwrite each other; or ``--out``, a file for one run or a folder for several):
``summary`` (the keys of the ``test_*`` figures without the prefix) and ``episodes`` (one row
each). A default file is replaced only by an evaluation of the same episodes; another draw
(e.g. another ``--seed``) is refused with a one-line error and needs ``--out``. It prints a
table row per run and a last line with the mean over runs (runs, e.g. seeds, are the unit of
statistics).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from omniexp.build import ConfigError, goal_observer, make_env
from omniexp.config import register_resolvers
from omniexp.ensemble import is_ensemble_folder, read_ensemble
from omniexp.env.goal_env import GoalObserver
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import Policy
from omniexp.env.safety import SafetyFilter, add_filter_arguments
from omniexp.env.tasks import TaskError, episode_set
from omniexp.errors import CheckpointError
from omniexp.runfiles import config_file, read_json
from omniexp.train.protocol import Tolerance, run_set

if TYPE_CHECKING:
    import torch

    from omniexp.agents.search import CriticVote, QFunction

POLICIES = ("best", "last", "last_target")
#: The run's actors (online, target, best) and its online critic, no replay buffer (a few
#: hundred kB): written by ``python -m omniexp.export RUN --format actors`` into committed
#: run summaries, so that a summary can be evaluated on new episodes (also with
#: ``--critic-search``) after its run folder is gone. Files written before 2026-12-21 hold
#: no critic.
ACTORS_FILE = "actors.pt"
ACTORS_FORMAT = "omniexp-actors-1"
#: The SB3 model of a peer folder (``benchmarks/peer_sb3.py``).
PEER_MODEL = "model.zip"
COLUMNS = (
    "within_goal_rate",
    "success_rate",
    "collision_rate",
    "out_of_map_rate",
    "position_error_median",
    "orientation_error_deg_median",
    "episodes",
)


def shipped_policy(run_dir: Path, cfg: DictConfig) -> str:
    """The policy a run shipped, as a ``--policy`` name: ``best`` for ``trainer.final_policy=
    best``; for ``last``, ``last_target`` if the run chose its target actor (``selected_actor``
    in ``metrics.json``; ``trainer.candidate_actors=[target]`` before the run has ended),
    else ``last``."""
    t = cfg.get("trainer", {})
    if str(t.get("final_policy", "last")) == "best":
        return "best"
    candidates = [str(c) for c in t.get("candidate_actors", ["online"])]
    if candidates == ["online"]:
        return "last"
    metrics = read_json(run_dir / "metrics.json")
    if metrics is not None:
        return "last_target" if metrics.get("selected_actor") == "target" else "last"
    if candidates == ["target"]:
        return "last_target"
    raise ConfigError(
        f"{run_dir}: which actor the run ships is chosen at its end (trainer.candidate_actors="
        f"{candidates}) and it has no metrics.json yet; pass --policy last or last_target"
    )


def load_policy(run_dir: Path, cfg: DictConfig, obs_dim: int, act_dim: int, which: str) -> Policy:
    """The run's actor as obs (obs_dim,) -> action (act_dim,) in [-1, 1]; ``best`` needs a
    ``trainer.final_policy=best`` checkpoint."""
    from omniexp.agents.networks import actor_policy

    return actor_policy(load_actor(run_dir, cfg, obs_dim, act_dim, which))


def load_policy_and_critic(
    run_dir: Path, cfg: DictConfig, obs_dim: int, act_dim: int, which: str
) -> tuple[Policy, QFunction]:
    """:func:`load_policy` and :func:`load_critic` with ``checkpoints/last.pt`` (replay buffer
    and all) read once."""
    from omniexp.agents.networks import actor_policy
    from omniexp.agents.search import critic_q

    if not (run_dir / "checkpoints" / "last.pt").is_file():  # a summary's actors.pt
        q = load_critic(run_dir, cfg, obs_dim, act_dim)
        return load_policy(run_dir, cfg, obs_dim, act_dim, which), q
    agent, state = load_agent(run_dir, cfg, obs_dim, act_dim)
    _refuse_stochastic(agent, run_dir)
    return actor_policy(select_actor(agent, state, which, run_dir)), critic_q(agent)


def load_ensemble(folder: Path, obs_dim: int, act_dim: int) -> tuple[CriticVote, str, list[Path]]:
    """An ensemble folder's (:mod:`omniexp.ensemble`) vote of its members' actors by their
    critics, its policy name ``ensemble<K>:<policy>`` (``shipped``: each member's) and its
    member folders."""
    from omniexp.agents.search import CriticVote

    members, policy = read_ensemble(folder)
    policies, critics = [], []
    for member in members:
        cfg = _load_config(member)
        actor, critic = load_policy_and_critic(
            member, cfg, obs_dim, act_dim, policy or shipped_policy(member, cfg)
        )
        policies.append(actor)
        critics.append(critic)
    name = f"ensemble{len(members)}:{policy or 'shipped'}"
    return CriticVote(policies, critics), name, members


def _refuse_stochastic(agent: Any, run_dir: Path) -> None:
    if agent.stochastic:
        raise ConfigError(
            f"{run_dir}: the critic's search needs a deterministic actor (TD3 / DDPG); the "
            f"run trained {type(agent).__name__}"
        )


def load_critic(run_dir: Path, cfg: DictConfig, obs_dim: int, act_dim: int) -> QFunction:
    """The run's online critic (the min of TD3's twins) from ``checkpoints/last.pt``, else from
    the folder's :data:`ACTORS_FILE`; refused for a stochastic actor (SAC)."""
    from omniexp.agents.search import critic_q
    from omniexp.build import make_agent

    if (run_dir / "checkpoints" / "last.pt").is_file():
        agent, _ = load_agent(run_dir, cfg, obs_dim, act_dim)
    else:
        saved = _saved_actors(run_dir)
        if "critic" not in saved:
            raise CheckpointError(
                f"{run_dir / ACTORS_FILE}: holds no critic (exported before 2026-12-21); "
                "the critic's search needs checkpoints/last.pt or a new export"
            )
        agent = make_agent(cfg, obs_dim, act_dim)
        agent.critic.load_state_dict(saved["critic"])
    _refuse_stochastic(agent, run_dir)
    return critic_q(agent)


def load_agent(
    run_dir: Path, cfg: DictConfig, obs_dim: int, act_dim: int
) -> tuple[Any, dict[str, Any]]:
    """The run's agent (actors and critics) as ``checkpoints/last.pt`` left it, and the
    checkpoint's state."""
    from omniexp.build import make_agent
    from omniexp.train.checkpoint import load_checkpoint

    state = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    agent = make_agent(cfg, obs_dim, act_dim)
    agent.load_state_dict(state["agent"])
    return agent, state


def load_actor(
    run_dir: Path, cfg: DictConfig, obs_dim: int, act_dim: int, which: str
) -> torch.nn.Module:
    """The run's actor network (a ``torch.nn.Module``: obs (B, obs_dim) -> action
    (B, act_dim) in [-1, 1]) from ``checkpoints/last.pt``: the last policy, for
    ``last_target`` its target actor, for ``best`` the checkpoint's best actor (a
    ``trainer.final_policy=best`` run). A folder without the checkpoint but with
    :data:`ACTORS_FILE` (a committed run summary, ``results/``) is read from that file."""
    if not (run_dir / "checkpoints" / "last.pt").is_file() and (run_dir / ACTORS_FILE).is_file():
        return load_saved_actor(run_dir, cfg, obs_dim, act_dim, which)
    agent, state = load_agent(run_dir, cfg, obs_dim, act_dim)
    return select_actor(agent, state, which, run_dir)


def actors_state(run_dir: Path, cfg: DictConfig, obs_dim: int, act_dim: int) -> dict[str, Any]:
    """The run's actors as :data:`ACTORS_FILE` holds them: under ``agent``, ``actor``,
    ``actor_target`` and (a ``trainer.final_policy=best`` run) ``best``, each a state dict of
    ``checkpoints/last.pt``."""
    agent, state = load_agent(run_dir, cfg, obs_dim, act_dim)
    actors: dict[str, Any] = {
        "actor": agent.actor.state_dict(),
        "actor_target": agent.actor_target.state_dict(),
        "critic": agent.critic.state_dict(),
    }
    if state.get("best"):
        actors["best"] = state["best"]["actor"]
    return {"format": ACTORS_FORMAT, "agent": actors}


def _saved_actors(run_dir: Path) -> dict[str, Any]:
    """The state dicts of the folder's :data:`ACTORS_FILE` (under ``actor``, ...)."""
    from omniexp.train.checkpoint import load_checkpoint

    path = run_dir / ACTORS_FILE
    state = load_checkpoint(path)
    if state["format"] != ACTORS_FORMAT:
        raise CheckpointError(f"{path}: not an actors file ({ACTORS_FORMAT})")
    return dict(state["agent"])


def load_saved_actor(
    run_dir: Path, cfg: DictConfig, obs_dim: int, act_dim: int, which: str
) -> torch.nn.Module:
    """``which`` actor (see :func:`load_actor`) from the folder's :data:`ACTORS_FILE`."""
    from omniexp.build import make_agent

    path = run_dir / ACTORS_FILE
    saved = _saved_actors(run_dir)
    agent = make_agent(cfg, obs_dim, act_dim)
    agent.actor.load_state_dict(saved["actor"])
    agent.actor_target.load_state_dict(saved["actor_target"])
    if which == "best" and "best" not in saved:
        raise CheckpointError(
            f"{path}: no best policy (the run used trainer.final_policy=last; pass --policy last)"
        )
    return select_actor(agent, {"best": {"actor": saved.get("best")}}, which, run_dir)


def select_actor(agent: Any, state: dict[str, Any], which: str, run_dir: Path) -> torch.nn.Module:
    """``which`` actor of a loaded agent and its checkpoint ``state`` (see :func:`load_actor`);
    ``best`` loads the checkpoint's best actor into the online actor."""
    actor = agent.actor_target if which == "last_target" else agent.actor
    if which == "best":
        best = state.get("best")
        if not best:
            raise CheckpointError(
                f"checkpoint {run_dir / 'checkpoints' / 'last.pt'}: no best policy "
                "(the run used trainer.final_policy=last; pass --policy last)"
            )
        actor.load_state_dict(best["actor"])
    return actor


class GoalPolicy:
    """An SB3 model as a :data:`Policy` of an :class:`OmniPoseEnv`: it ignores the env's own
    observation and acts greedily on the goal env's observation of the env's state."""

    def __init__(self, model: Any, env: OmniPoseEnv, observer: GoalObserver) -> None:
        self.model, self.env, self.observer = model, env, observer

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(self.observer.observe(self.env), deterministic=True)
        return np.asarray(action, dtype=np.float32).reshape(self.env.action_space.shape)


def sb3_class(path: Path) -> Any:
    """The SB3 (or sb3-contrib) algorithm class that saved ``path``, read from the file."""
    import importlib
    import zipfile

    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
        module = str(data["policy_class"]["__module__"])  # e.g. stable_baselines3.sac.policies
    except (OSError, KeyError, TypeError, ValueError, zipfile.BadZipFile) as exc:
        raise CheckpointError(f"{path}: not a Stable-Baselines3 model file ({exc})") from None
    package = module.rsplit(".", 1)[0]
    if not package.startswith(("stable_baselines3.", "sb3_contrib.")):
        raise CheckpointError(f"{path}: saved by {package}, not Stable-Baselines3")
    try:
        return getattr(importlib.import_module(package), package.rsplit(".", 1)[-1].upper())
    except (ImportError, AttributeError):
        raise CheckpointError(f"{path}: saved by {package}, which cannot be imported") from None


def load_sb3_policy(path: Path, env: OmniPoseEnv, observer: GoalObserver) -> GoalPolicy:
    """The SB3 model at ``path`` driving ``env``; its observation space must be the goal
    env's for the config (``observer``)."""
    cls = sb3_class(path)
    # the replay buffer is not saved with the model: a one-row plain buffer instead of HER's
    # (which would need the training env)
    none: dict[str, Any] = {
        "replay_buffer_class": None,
        "replay_buffer_kwargs": {},
        "buffer_size": 1,
    }
    model = cls.load(path, device="cpu", custom_objects=none)
    space = getattr(model.observation_space, "spaces", {})
    want = {"observation": 4 + observer.n_sensed, "achieved_goal": 4, "desired_goal": 4}
    got = {key: getattr(space.get(key), "shape", (None,))[0] for key in want}
    if got != want:
        raise CheckpointError(
            f"{path}: the model observes {got}, the config's goal env {want} "
            "(state.n_obstacles obstacles, 3 entries each)"
        )
    if model.action_space.shape != env.action_space.shape:
        raise CheckpointError(
            f"{path}: the model acts in {model.action_space.shape}, the config's env in "
            f"{env.action_space.shape} (action)"
        )
    return GoalPolicy(model, env, observer)


def is_peer_folder(path: Path) -> bool:
    """A folder with an SB3 ``model.zip`` and no omniexp checkpoint."""
    return (path / PEER_MODEL).is_file() and not (path / "checkpoints" / "last.pt").is_file()


def _load_config(source: Path) -> DictConfig:
    """A run folder's config, or a config YAML (e.g. a ``resolved_config.yaml``)."""
    path = source if source.is_file() else config_file(source)
    if not path.is_file():
        raise ConfigError(f"{source}: no resolved_config.yaml (a run folder or a config YAML)")
    cfg = OmegaConf.load(path)
    if not isinstance(cfg, DictConfig) or "env" not in cfg or "trainer" not in cfg:
        raise ConfigError(f"{path}: not a composed omniexp config (needs env and trainer)")
    return cfg


#: ``trainer`` keys that define a run's test episodes and what "within goal" means.
PROTOCOL_KEYS = ("test_episodes", "test_seed", "goal_position_tol", "goal_orientation_tol_deg")


def with_episodes_of(cfg: DictConfig, source: DictConfig) -> DictConfig:
    """``cfg`` (a policy's run) on ``source``'s episodes: ``source``'s whole ``env`` group (map,
    obstacles, start, target, task distribution, step limit) and its test-set keys
    (:data:`PROTOCOL_KEYS`); the policy's state, action, reward and termination stay."""
    merged = cfg.copy()
    merged.env = source.env
    for key in PROTOCOL_KEYS:
        if key in source.trainer:
            merged.trainer[key] = source.trainer[key]
    return merged


def _layouts(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    low, sep, high = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return int(low), int(high)
    except ValueError:
        raise ConfigError(f"--layouts: need A:B (layout seeds A .. B-1), got {text!r}") from None


def evaluate_run(
    run_dir: Path,
    policy_name: str | None,
    episodes: int | None,
    layouts: tuple[int, int] | None,
    seed: int | None,
    controller: str | None,
    sb3: Path | None = None,
    episodes_from: Path | None = None,
    draw: Path | None = None,
    paper_episode: bool = False,
    critic_search: int | None = None,
    before: Callable[[str | None, list[dict[str, Any]]], None] | None = None,
    safety_filter: tuple[float, float] | bool | None = None,
) -> dict[str, Any]:
    """One run's evaluation record: what was evaluated on which episodes, the summary and
    the episodes. ``sb3``: that SB3 model on ``run_dir``'s episodes (a run folder or a
    config YAML); a peer folder's own model without. ``episodes_from``: the episodes of that
    run folder or config instead (:func:`with_episodes_of`). ``paper_episode``: only the
    config's fixed episode (``env.configured_task``). ``critic_search``: act with the critic's
    search over that many random candidates (:class:`~omniexp.agents.search.SearchPolicy`).
    ``before(model, tasks)``: called with the SB3 model path (or None) and the episodes'
    tasks once they are drawn and before any is run, e.g. to refuse an output file.
    ``safety_filter``: (margin [m], rate) of a :class:`~omniexp.env.safety.SafetyFilter` put
    into the env; False: none; None: the config's own (``env.safety_filter``)."""
    cfg = _load_config(run_dir)
    if episodes_from is not None:
        cfg = with_episodes_of(cfg, _load_config(episodes_from))
    if sb3 is None and controller is None and is_peer_folder(run_dir):
        sb3 = run_dir / PEER_MODEL
    if sb3 is not None and policy_name is not None:
        raise ConfigError("--policy: an SB3 model has one policy; drop --policy")
    if sb3 is not None and critic_search is not None:
        raise ConfigError("--critic-search: searches an omniexp run's critic, not an SB3 model's")
    if sb3 is None and controller is None and run_dir.is_file():
        raise ConfigError(f"{run_dir}: a config file has no policy; add --sb3 MODEL.zip")
    is_ensemble = controller is None and is_ensemble_folder(run_dir)
    members: list[Path] = []
    t = cfg.trainer
    env = make_env(cfg, evaluation=True)
    count = int(t.get("test_episodes", 100)) if episodes is None else episodes
    draw_seed = int(t.get("test_seed", 2)) if seed is None else seed
    if paper_episode:
        tasks = [env.configured_task]
    else:
        tasks = episode_set(
            env.task_distribution, env.configured_task, draw_seed, count, "test", layouts
        )
    if before is not None:
        before(str(sb3) if sb3 is not None else None, [task.to_dict() for task in tasks])
    tol = Tolerance(
        float(t.get("goal_position_tol", 0.02)), float(t.get("goal_orientation_tol_deg", 1.0))
    )
    if controller == "reference":
        from omniexp.controllers.reference import ReferenceController, reference_terminations
        from omniexp.env.actions import WheelSpeeds

        env.action_def = WheelSpeeds()  # it commands wheel speeds, whatever the preset
        env.action_space = env.action_def.space(env.kinematics)
        env.terminations = reference_terminations()
        policy: Any = ReferenceController(env)
        which = "reference"
    elif sb3 is not None:
        import torch

        torch.set_num_threads(1)
        policy = load_sb3_policy(sb3, env, goal_observer(cfg))
        which = f"sb3:{type(policy.model).__name__}"
    else:
        import torch

        torch.set_num_threads(1)
        obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
        assert obs_shape is not None and act_shape is not None
        if is_ensemble:
            if policy_name is not None or critic_search is not None:
                raise ConfigError(
                    f"{run_dir}: an ensemble's policy is its members' vote "
                    f"(ensemble.json); drop --policy / --critic-search"
                )
            policy, which, members = load_ensemble(run_dir, obs_shape[0], act_shape[0])
        elif critic_search is None:
            which = policy_name or shipped_policy(run_dir, cfg)
            policy = load_policy(run_dir, cfg, obs_shape[0], act_shape[0], which)
        else:
            from omniexp.agents.search import CriticSearch, SearchPolicy

            which = policy_name or shipped_policy(run_dir, cfg)
            greedy, q = load_policy_and_critic(run_dir, cfg, obs_shape[0], act_shape[0], which)
            policy = SearchPolicy(greedy, CriticSearch(q, act_shape[0], critic_search))
            which = f"{which}+critic_search{critic_search}"
    if safety_filter is False:
        env.safety_filter = None
    elif isinstance(safety_filter, tuple):  # into the env: whatever acts passes it
        SafetyFilter.check(env.action_def)
        env.safety_filter = SafetyFilter(*safety_filter)
    if env.safety_filter is not None:
        which = f"{which}+safety_filter"
    summary, rows = run_set(env, policy, tasks, tol)
    filtered = env.safety_filter.record() if env.safety_filter is not None else None
    if draw is not None:
        draw_failures(env, policy, tasks, rows, draw / run_dir.name)
    return {
        "run_dir": str(run_dir),
        "policy": which,
        **({"model": str(sb3)} if sb3 is not None else {}),
        "seed": None if paper_episode else draw_seed,
        "paper_episode": paper_episode,
        "critic_search": critic_search,
        **({"members": [str(m) for m in members]} if is_ensemble else {}),
        "safety_filter": filtered,
        "layouts": list(layouts) if layouts else None,
        "task": OmegaConf.to_container(cfg.env.task) if "task" in cfg.env else None,
        "episodes_from": str(episodes_from) if episodes_from is not None else None,
        "tolerance": {"position": tol.position, "orientation_deg": tol.orientation_deg},
        "summary": summary,
        "episodes": rows,
    }


def draw_failures(
    env: OmniPoseEnv, policy: Any, tasks: list[Any], rows: list[dict[str, Any]], prefix: Path
) -> list[Path]:
    """Replay each episode of ``rows`` not within the goal and save its picture as
    ``<prefix>_episode<NNN>.png``; returns the files. Raises ValueError if a replay does not
    end where its row says (a policy or env that is not deterministic)."""
    from omniexp.env.render import episode_figure
    from omniexp.env.rollout import run_episode

    files = []
    for i, (task, row) in enumerate(zip(tasks, rows, strict=True)):
        if row["within_goal"]:
            continue
        result = run_episode(env, policy, options={"task": task})
        error = result.metrics["final_position_error"]
        if error != row["final_position_error"]:
            raise ValueError(
                f"--draw-failures: episode {i} replayed to {error} m, not "
                f"{row['final_position_error']} m: the policy is not deterministic"
            )
        title = (
            f"episode {i}: {row['termination']}, {error:.3f} m / "
            f"{row['orientation_error_deg']:.1f} deg after {row['episode_length']} steps"
        )
        fig = episode_figure(env.world, task.start, task.target, env.d0, result.path, title=title)
        path = prefix.with_name(f"{prefix.name}_episode{i:03d}.png")
        fig.savefig(path, dpi=80)
        files.append(path)
    return files


def _out_path(
    run_dir: Path,
    out: Path | None,
    several: bool,
    controller: str | None,
    model: str | None,
    episodes_from: Path | None = None,
    paper_episode: bool = False,
    critic_search: int | None = None,
    safety_filter: bool | None = None,
) -> Path:
    name = "evaluation_reference.json" if controller == "reference" else "evaluation.json"
    if critic_search is not None:
        name = "evaluation_critic_search.json"
    if safety_filter is not None:
        name = name.replace(
            ".json", "_safety_filter.json" if safety_filter else "_no_safety_filter.json"
        )
    if paper_episode:
        name = name.replace(".json", "_paper_episode.json")
    if episodes_from is not None:  # never the run's own evaluation file
        parts = episodes_from.resolve().parts
        where = parts[-3:-1] if episodes_from.is_file() else parts[-2:]
        name = name.replace(".json", f"_on_{'_'.join(where)}.json")
    if out is None:  # an SB3 model's evaluation lands beside the model
        return Path(model).parent / name if model else run_dir / name
    if several or out.is_dir():
        out.mkdir(parents=True, exist_ok=True)
        return out / f"{run_dir.name}_{name}" if several else out / name
    out.parent.mkdir(parents=True, exist_ok=True)
    return out


#: What makes two evaluation records the same episodes.
TASK_KEYS = ("layout_seed", "start", "target")


def _keep_other_draw(path: Path, tasks: list[dict[str, Any]]) -> None:
    """ConfigError if the default output ``path`` holds an evaluation of episodes other than
    ``tasks`` (e.g. another ``--seed``): re-running the same evaluation replaces it, another
    draw needs ``--out``."""
    if not path.is_file():
        return
    old: Any = None
    try:
        old = json.loads(path.read_text())
        same = [[e[k] for k in TASK_KEYS] for e in old["episodes"]] == [
            [e[k] for k in TASK_KEYS] for e in tasks
        ]
    except (ValueError, KeyError, TypeError):
        same = False
    if not same:
        seed = old.get("seed") if isinstance(old, dict) else None
        raise ConfigError(
            f"{path} holds an evaluation of other episodes (seed {seed}); pass --out to keep both"
        )


def _cell(value: float) -> str:
    return f"{value:.4g}" if math.isfinite(value) else "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "run_dirs", type=Path, nargs="*", help="run or peer folders (with --sb3: one, or a YAML)"
    )
    parser.add_argument(
        "--policy", help="best | last | last_target (default: the run's shipped policy)"
    )
    parser.add_argument("--episodes", type=int, help="episodes (default: the run's test set)")
    parser.add_argument("--layouts", help="A:B: random layouts A .. B-1, spread evenly")
    parser.add_argument("--seed", type=int, help="seed of the episodes (default: test_seed)")
    parser.add_argument("--controller", help="reference: the classical controller instead")
    parser.add_argument("--out", type=Path, help="output file (one run) or folder")
    parser.add_argument("--sb3", type=Path, help="an SB3 model (.zip) on the given episodes")
    parser.add_argument(
        "--episodes-from",
        type=Path,
        help="a run folder or config YAML: its test episodes (env and test set) instead",
    )
    parser.add_argument(
        "--paper-episode",
        action="store_true",
        help="the config's one fixed episode (Tables 5 and 6's) instead of a test set",
    )
    parser.add_argument(
        "--critic-search",
        type=int,
        metavar="M",
        help="act with the critic's best of the policy's action and M random candidates",
    )
    add_filter_arguments(parser, shape=True)
    parser.add_argument(
        "--draw-failures",
        type=Path,
        metavar="DIR",
        help="a new or empty folder: a picture of each episode not within the goal",
    )
    args = parser.parse_args(argv)
    try:
        draw = args.draw_failures
        if draw is not None and draw.exists() and (not draw.is_dir() or any(draw.iterdir())):
            raise ConfigError(f"--draw-failures: {draw} exists and is not an empty folder")
        if args.policy is not None and args.policy not in POLICIES:
            raise ConfigError(
                f"--policy: must be one of {', '.join(POLICIES)}, got {args.policy!r}"
            )
        if args.controller not in (None, "reference"):
            raise ConfigError(f"--controller: must be reference, got {args.controller!r}")
        if args.episodes is not None and args.episodes < 1:
            raise ConfigError(f"--episodes: must be >= 1, got {args.episodes}")
        if args.seed is not None and args.seed < 0:
            raise ConfigError(f"--seed: must be >= 0, got {args.seed}")
        if args.critic_search is not None:
            if args.critic_search < 2:
                raise ConfigError(f"--critic-search: must be >= 2, got {args.critic_search}")
            if args.controller is not None or args.sb3 is not None:
                raise ConfigError(
                    "--critic-search: searches an omniexp run's critic; drop --controller / --sb3"
                )
        shield_options = [
            f"--safety-{k}" for k in ("margin", "rate") if getattr(args, f"safety_{k}") is not None
        ]
        if shield_options and args.safety_filter is not True:
            raise ConfigError(
                f"{', '.join(shield_options)}: set the filter's shape; add --safety-filter"
            )
        if args.safety_margin is None:
            args.safety_margin = SafetyFilter().margin
        if args.safety_rate is None:
            args.safety_rate = SafetyFilter().rate
        if args.safety_margin < 0:
            raise ConfigError(f"--safety-margin: must be >= 0 m, got {args.safety_margin}")
        if not 0 < args.safety_rate <= 1:
            raise ConfigError(f"--safety-rate: must be in (0, 1], got {args.safety_rate}")
        layouts = _layouts(args.layouts)
        if args.paper_episode:
            keys = ("episodes", "layouts", "seed")
            given = [f"--{k}" for k in keys if getattr(args, k) is not None]
            if given:
                raise ConfigError(f"--paper-episode: one fixed episode; drop {', '.join(given)}")
        if args.sb3 is not None:
            if args.controller is not None:
                raise ConfigError("--sb3: drives the model; drop --controller")
            if not args.sb3.is_file():
                raise ConfigError(f"--sb3: no model file {args.sb3}")
            if len(args.run_dirs) > 1:
                raise ConfigError("--sb3: one model on one run folder or config YAML")
            args.run_dirs = args.run_dirs or [args.sb3.parent]
        if not args.run_dirs:
            raise ConfigError("give a run folder (or --sb3 MODEL.zip)")
        if args.episodes_from is not None:
            if args.sb3 is not None:
                raise ConfigError("--episodes-from: not with --sb3 (the model's goal env)")
            _load_config(args.episodes_from)
        for run_dir in args.run_dirs:  # every folder readable before the table starts
            _load_config(run_dir)
            if is_ensemble_folder(run_dir):
                read_ensemble(run_dir)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    register_resolvers()
    if draw is not None:
        draw.mkdir(parents=True, exist_ok=True)
    shield_setting = (
        (args.safety_margin, args.safety_rate) if args.safety_filter else args.safety_filter
    )
    summaries = []
    print("| run | policy | " + " | ".join(COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 2) + "|")
    several = len(args.run_dirs) > 1
    for run_dir in args.run_dirs:

        def out_path(model: str | None, run_dir: Path = run_dir) -> Path:
            return _out_path(
                run_dir, args.out, several, args.controller, model,
                args.episodes_from, args.paper_episode, args.critic_search,
                args.safety_filter,
            )  # fmt: skip

        def keep(model: str | None, tasks: list[dict[str, Any]]) -> None:
            if args.out is None:  # refused before the episodes are run
                _keep_other_draw(out_path(model), tasks)

        try:
            record = evaluate_run(
                run_dir, args.policy, args.episodes, layouts, args.seed, args.controller,
                args.sb3, args.episodes_from, draw, args.paper_episode, args.critic_search,
                keep, shield_setting,
            )  # fmt: skip
            path = out_path(record.get("model"))
            tmp = path.with_name(f".{path.name}.tmp")
            tmp.write_text(json.dumps(record, indent=1) + "\n")
            tmp.replace(path)
        except (ConfigError, CheckpointError, TaskError, OSError, ValueError) as exc:
            line = str(exc).splitlines()[0]
            prefix = "" if line.startswith(str(run_dir)) else f"{run_dir}: "
            print(f"error: {prefix}{line}", file=sys.stderr)
            return 2
        summary = record["summary"]
        summaries.append(summary)
        cells = " | ".join(_cell(float(summary[c])) for c in COLUMNS)
        print(f"| {run_dir} | {record['policy']} | {cells} |")
    mean = {c: sum(float(s[c]) for s in summaries) / len(summaries) for c in COLUMNS}
    cells = " | ".join(_cell(mean[c]) for c in COLUMNS)
    print(f"| mean over {len(summaries)} runs | | {cells} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
