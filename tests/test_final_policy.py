"""``trainer.final_policy``: report the last policy, or the best validated one's."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_trainer import compose_tiny, run_tiny

from omniexp.build import ConfigError, make_trainer
from omniexp.train.protocol import SUMMARY_KEYS, validation_score
from omniexp.train.selection import selection_score


def _evaluations(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "evaluations.jsonl").read_text().splitlines()]


def _validation_scores(evals: list[dict]) -> list[float]:
    return [validation_score({k: e[f"val_{k}"] for k in SUMMARY_KEYS}) for e in evals]


def test_best_reports_the_best_validated_policy_and_keeps_the_last(tmp_path: Path) -> None:
    metrics = run_tiny(tmp_path, "trainer.final_policy=best", "trainer.eval_interval=50")
    evals = _evaluations(tmp_path)
    assert [e["step"] for e in evals] == [50, 100, 150, 200, 250, 300]
    assert all(e["val_episodes"] == 20 for e in evals)
    chosen = evals[int(np.argmin(_validation_scores(evals)))]
    assert metrics["selected_step"] == chosen["step"]
    # the env and the policy are deterministic: re-running the stored actor repeats its episode
    assert metrics["final_position_error"] == chosen["final_position_error"]
    assert metrics["orientation_error_deg"] == chosen["orientation_error_deg"]
    assert metrics["last_final_position_error"] == evals[-1]["final_position_error"]
    path = np.load(tmp_path / "final_path.npy")
    target = compose_tiny().env.target
    assert math.hypot(path[-1, 0] - target[0], path[-1, 1] - target[1]) == pytest.approx(
        metrics["final_position_error"]
    )
    assert json.loads((tmp_path / "metrics.json").read_text())["selected_step"] == chosen["step"]
    # the shipped (selected) policy's test set, and the last policy's beside it
    assert metrics["test_episodes"] == 100 and metrics["last_test_episodes"] == 100
    rows = (tmp_path / "test_episodes.jsonl").read_text().splitlines()
    assert len(rows) == 100
    within = np.mean([json.loads(r)["within_goal"] for r in rows])
    assert metrics["test_within_goal_rate"] == pytest.approx(within)


def test_selection_never_reads_a_test_episode(tmp_path: Path) -> None:
    """Other test episodes (another test_seed) change the test figures, not the selection."""
    runs = {}
    for test_seed in (2, 77):
        run_dir = tmp_path / f"t{test_seed}"
        runs[test_seed] = run_tiny(
            run_dir, "trainer.final_policy=best", "trainer.eval_interval=50",
            f"trainer.test_seed={test_seed}",
        )  # fmt: skip
        runs[test_seed]["evaluations"] = _evaluations(run_dir)
        rows = (run_dir / "test_episodes.jsonl").read_text().splitlines()
        runs[test_seed]["rows"] = [json.loads(r) for r in rows]
    a, b = runs[2], runs[77]
    assert a["rows"] != b["rows"]  # the test episodes and their outcomes differ
    assert a["selected_step"] == b["selected_step"]
    assert a["evaluations"] == b["evaluations"]  # every validation result is the same
    assert a["final_position_error"] == b["final_position_error"]


def test_best_without_a_validation_set_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"trainer\.final_policy: best selects on the valid"):
        make_trainer(compose_tiny("trainer.final_policy=best", "trainer.eval_episodes=0"), tmp_path)


def test_last_is_the_default_and_adds_no_keys(tmp_path: Path) -> None:
    metrics = run_tiny(tmp_path)
    assert "selected_step" not in metrics and "last_final_position_error" not in metrics
    assert metrics["final_position_error"] == _evaluations(tmp_path)[-1]["final_position_error"]


def test_selection_score_prefers_safe_precise_episodes() -> None:
    base = {"collision": False, "out_of_map": False}
    near = selection_score({**base, "final_position_error": 0.01, "orientation_error_deg": 1.0})
    far = selection_score({**base, "final_position_error": 0.05, "orientation_error_deg": 0.0})
    crashed = selection_score(
        {**base, "collision": True, "final_position_error": 0.0, "orientation_error_deg": 0.0}
    )
    assert near < far < crashed == math.inf


def test_unknown_final_policy_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"trainer\.final_policy: must be one of last, best"):
        make_trainer(compose_tiny("trainer.final_policy=worst"), tmp_path)


def _target_scores(evals: list[dict]) -> list[float]:
    return [validation_score({k: e[f"target_val_{k}"] for k in SUMMARY_KEYS}) for e in evals]


def test_the_target_actor_as_a_candidate_changes_the_selection_only(tmp_path: Path) -> None:
    """``trainer.candidate_actors=[online,target]``: the target actor is validated at every
    evaluation and may be shipped; the training stream and the online figures are unchanged."""
    from omniexp.train.checkpoint import load_checkpoint

    common = ("trainer.final_policy=best", "trainer.eval_interval=50")
    alone = run_tiny(tmp_path / "online", *common)
    both = run_tiny(tmp_path / "both", *common, "trainer.candidate_actors=[online,target]")
    evals, evals_alone = _evaluations(tmp_path / "both"), _evaluations(tmp_path / "online")
    assert [{k: v for k, v in e.items() if not k.startswith("target_")} for e in evals] == (
        evals_alone
    )
    assert all(e["target_val_episodes"] == 20 for e in evals)
    assert {k: v for k, v in both.items() if k.startswith("last_test_")} == {
        k: v for k, v in alone.items() if k.startswith("last_test_")
    }
    ckpt = {
        name: load_checkpoint(tmp_path / name / "checkpoints" / "last.pt")
        for name in ("online", "both")
    }
    for net in ("actor", "actor_target", "critic"):
        a, b = ckpt["online"]["agent"][net], ckpt["both"]["agent"][net]
        assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a), net
    # the best of (step, actor) on validation; ties keep the earlier step, online first
    pairs = zip(_validation_scores(evals), _target_scores(evals), strict=True)
    scores = [s for pair in pairs for s in pair]
    pick = int(np.argmin(scores))
    assert both["selected_step"] == evals[pick // 2]["step"]
    assert both["selected_actor"] == ("online", "target")[pick % 2]
    assert alone["selected_actor"] == "online"
    assert both["last_target_test_episodes"] == 100


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["trainer.candidate_actors=[]"], r"trainer\.candidate_actors: a non-empty list"),
        (["trainer.candidate_actors=[online,online]"], r"trainer\.candidate_actors: a non-empty"),
        (["trainer.candidate_actors=[polyak]"], r"of distinct names from online, target, got"),
    ],
)
def test_bad_candidate_actors_are_config_errors(
    tmp_path: Path, overrides: list[str], message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        make_trainer(compose_tiny(*overrides), tmp_path)


def test_last_with_the_target_actor_ships_the_last_target_actor(tmp_path: Path) -> None:
    """``final_policy=last candidate_actors=[target]``: the last target actor is shipped (no
    selection); ``[online,target]``: the better of the two on the last validation."""
    target = run_tiny(tmp_path / "t", "trainer.candidate_actors=[target]")
    assert (target["selected_actor"], target["selected_step"]) == ("target", 300)
    for key in SUMMARY_KEYS:
        assert target[f"test_{key}"] == target[f"last_target_test_{key}"]
    online = run_tiny(tmp_path / "o")
    assert {k: v for k, v in target.items() if k.startswith("last_test_")} == {
        f"last_{k}": v for k, v in online.items() if k.startswith("test_")
    }
    both = run_tiny(tmp_path / "b", "trainer.candidate_actors=[online,target]")
    last = _evaluations(tmp_path / "b")[-1]
    on = validation_score({k: last[f"val_{k}"] for k in SUMMARY_KEYS})
    tg = validation_score({k: last[f"target_val_{k}"] for k in SUMMARY_KEYS})
    assert both.get("selected_actor", "online") == ("target" if tg < on else "online")
