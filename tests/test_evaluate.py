"""``python -m omniexp.evaluate``: the test protocol from outside a run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_trainer import run_tiny

from omniexp import evaluate
from omniexp.env.tasks import LAYOUT_SEEDS
from omniexp.evaluate import main
from omniexp.train.protocol import SUMMARY_KEYS

RANDOM = ["env.task.start=random", "env.task.target=random", "env.task.layout=random"]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    run_dir = tmp_path_factory.mktemp("run")
    metrics = run_tiny(
        run_dir, *RANDOM, "trainer.final_policy=best", "trainer.test_episodes=30",
        "trainer.candidate_actors=[online,target]",
    )  # fmt: skip
    return run_dir, metrics


def _without_evaluations(run_dir: Path) -> None:
    """Remove the default evaluation files earlier tests wrote into the shared run folder."""
    for path in run_dir.glob("evaluation*.json"):
        path.unlink()


def test_reproduces_the_runs_own_test_figures(
    run: tuple[Path, dict], capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir, metrics = run
    assert main([str(run_dir)]) == 0
    record = json.loads((run_dir / "evaluation.json").read_text())
    assert record["policy"] == "best"  # the run's shipped policy
    assert record["summary"] == {k: metrics[f"test_{k}"] for k in SUMMARY_KEYS}
    rows = [json.loads(r) for r in (run_dir / "test_episodes.jsonl").read_text().splitlines()]
    assert record["episodes"] == rows
    assert main([str(run_dir), "--policy", "last", "--out", str(run_dir / "last.json")]) == 0
    last = json.loads((run_dir / "last.json").read_text())["summary"]
    assert last == {k: metrics[f"last_test_{k}"] for k in SUMMARY_KEYS}
    out_target = run_dir / "last_target.json"
    assert main([str(run_dir), "--policy", "last_target", "--out", str(out_target)]) == 0
    target = json.loads(out_target.read_text())["summary"]
    assert target == {k: metrics[f"last_target_test_{k}"] for k in SUMMARY_KEYS}
    out = capsys.readouterr().out.splitlines()
    assert out[-1].startswith("| mean over 1 runs |")


def test_a_run_shipping_its_target_actor_is_reproduced_by_default(tmp_path: Path) -> None:
    """``trainer.final_policy=last trainer.candidate_actors=[target]`` (experiment=any_pose)
    ships the last target actor: the default policy is that one, not the online actor."""
    metrics = run_tiny(
        tmp_path, *RANDOM, "trainer.test_episodes=12", "trainer.candidate_actors=[target]"
    )
    assert metrics["selected_actor"] == "target"
    assert main([str(tmp_path)]) == 0
    record = json.loads((tmp_path / "evaluation.json").read_text())
    assert record["policy"] == "last_target"
    assert record["summary"] == {k: metrics[f"test_{k}"] for k in SUMMARY_KEYS}
    assert main([str(tmp_path), "--policy", "last", "--out", str(tmp_path / "last.json")]) == 0
    last = json.loads((tmp_path / "last.json").read_text())["summary"]
    assert last == {k: metrics[f"last_test_{k}"] for k in SUMMARY_KEYS}


def test_the_reference_controller_runs_the_same_episodes_into_its_own_file(
    run: tuple[Path, dict],
) -> None:
    run_dir, _ = run
    _without_evaluations(run_dir)  # another test's evaluation.json holds other episodes
    assert main([str(run_dir), "--episodes", "6"]) == 0
    assert main([str(run_dir), "--episodes", "6", "--controller", "reference"]) == 0
    policy = json.loads((run_dir / "evaluation.json").read_text())
    floor = json.loads((run_dir / "evaluation_reference.json").read_text())
    tasks = [{k: e[k] for k in ("layout_seed", "start", "target")} for e in policy["episodes"]]
    assert tasks == [
        {k: e[k] for k in ("layout_seed", "start", "target")} for e in floor["episodes"]
    ]
    assert floor["policy"] == "reference"
    # 100-step tiny episodes are too short to arrive; the floor heads there without crashing
    assert floor["summary"]["collision_rate"] == floor["summary"]["out_of_map_rate"] == 0
    median = "position_error_median"
    assert floor["summary"][median] < policy["summary"][median]


def test_the_safety_filter_is_recorded_beside_the_unfiltered_evaluation(
    run: tuple[Path, dict],
) -> None:
    run_dir, _ = run
    _without_evaluations(run_dir)
    assert main([str(run_dir), "--episodes", "6"]) == 0
    assert main([str(run_dir), "--episodes", "6", "--safety-filter"]) == 0
    plain = json.loads((run_dir / "evaluation.json").read_text())
    filtered = json.loads((run_dir / "evaluation_safety_filter.json").read_text())
    assert plain["safety_filter"] is None
    assert filtered["policy"] == plain["policy"] + "+safety_filter"
    shield = filtered["safety_filter"]
    assert (shield["margin"], shield["rate"]) == (0.02, 0.3)
    assert shield["steps"] == sum(e["episode_length"] for e in filtered["episodes"])
    assert 0 <= shield["interventions"] <= shield["steps"]
    assert filtered["summary"]["collision_rate"] == filtered["summary"]["out_of_map_rate"] == 0


def test_layouts_spread_the_episodes_evenly(run: tuple[Path, dict], tmp_path: Path) -> None:
    run_dir, _ = run
    out = tmp_path / "e.json"
    args = [str(run_dir), "--episodes", "6", "--layouts", "500:503", "--seed", "9"]
    assert main([*args, "--out", str(out)]) == 0
    episodes = json.loads(out.read_text())["episodes"]
    assert [e["layout_seed"] for e in episodes] == [500, 501, 502, 500, 501, 502]
    low, _ = LAYOUT_SEEDS["test"]
    assert main([*args, "--out", str(tmp_path / "again.json")]) == 0
    assert json.loads((tmp_path / "again.json").read_text())["episodes"] == episodes
    assert all(e["layout_seed"] < low for e in episodes)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--layouts", "5"], "error: --layouts: need A:B"),
        (["--layouts", "9:3"], "--layouts: need 0 <= A < B"),
        (["--policy", "worst"], "error: --policy: must be one of best, last, last_target"),
        (["--episodes", "0"], "error: --episodes: must be >= 1"),
        (["--controller", "pid"], "error: --controller: must be reference"),
        (["--episodes-from", "/nonexistent"], "error: /nonexistent: no resolved_config.yaml"),
        (["--paper-episode", "--seed", "0"], "error: --paper-episode: one fixed episode; drop"),
        (["--safety-filter", "--safety-rate", "0"], "error: --safety-rate: must be in (0, 1]"),
        (["--safety-filter", "--safety-margin", "-1"], "error: --safety-margin: must be >= 0 m"),
        (["--safety-rate", "0.5"], "error: --safety-rate: set the filter's shape; add --safety"),
        (
            ["--no-safety-filter", "--safety-margin", "0.1"],
            "error: --safety-margin: set the filter's shape; add --safety-filter",
        ),
    ],
)
def test_bad_arguments_are_one_line_errors(
    run: tuple[Path, dict], capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    assert main([str(run[0]), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_a_missing_run_folder_is_one_line_before_anything_is_evaluated(
    run: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run folder that is not one stops the command before the table starts and before the
    good folders are evaluated: one error line naming it once, nothing written."""
    run_dir, _ = run
    before = sorted(p.name for p in run_dir.iterdir())
    missing = tmp_path / "no_such_run"
    assert main([str(run_dir), str(missing), "--episodes", "2"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    expected = f"error: {missing}: no resolved_config.yaml (a run folder or a config YAML)"
    assert err.strip() == expected
    assert sorted(p.name for p in run_dir.iterdir()) == before


def test_another_draw_never_replaces_the_default_evaluation_file(
    run: tuple[Path, dict], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same evaluation again replaces evaluation.json; an evaluation of other episodes
    (another --seed) is refused with one line, before any episode is run, and leaves the
    file as it was."""
    run_dir, _ = run
    _without_evaluations(run_dir)
    args = [str(run_dir), "--episodes", "2", "--layouts", "500:502"]
    assert main([*args, "--seed", "3"]) == 0
    first = (run_dir / "evaluation.json").read_bytes()
    assert main([*args, "--seed", "3"]) == 0
    assert (run_dir / "evaluation.json").read_bytes() == first
    capsys.readouterr()

    def no_episodes(*_: object) -> None:
        raise AssertionError("episodes were run before the output file was checked")

    monkeypatch.setattr(evaluate, "run_set", no_episodes)
    assert main([*args, "--seed", "4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds an evaluation of other episodes (seed 3)" in err[0]
    assert "--out" in err[0]
    assert (run_dir / "evaluation.json").read_bytes() == first


def test_episodes_from_another_run_are_its_test_set_in_its_env(
    run: tuple[Path, dict], tmp_path: Path
) -> None:
    """A policy judged on another run's test episodes (e.g. an any-pose policy on the paper's
    map): that run's tasks, env and tolerance; the policy run's own files stay as they were."""
    run_dir, _ = run
    other = tmp_path / "paper_map"
    run_tiny(other, "env.task.start=random", "trainer.test_episodes=7", "trainer.test_seed=11")
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    assert main([str(run_dir), "--episodes-from", str(other)]) == 0
    new = [p for p in run_dir.iterdir() if p.is_file() and p.name not in before]
    assert len(new) == 1, new
    [written] = new
    assert written.name == f"evaluation_on_{tmp_path.name}_paper_map.json"
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.name in before} == before
    record = json.loads(written.read_text())
    own = [json.loads(r) for r in (other / "test_episodes.jsonl").read_text().splitlines()]
    keys = ("layout_seed", "start", "target")
    assert [[e[k] for k in keys] for e in record["episodes"]] == [[e[k] for k in keys] for e in own]
    assert record["episodes_from"] == str(other) and record["summary"]["episodes"] == 7
    # the reference controller on the same episodes, into its own file
    assert main([str(run_dir), "--episodes-from", str(other), "--controller", "reference"]) == 0
    assert (run_dir / f"evaluation_reference_on_{tmp_path.name}_paper_map.json").is_file()


def test_draw_failures_pictures_exactly_the_episodes_not_within_the_goal(
    run: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir, _ = run
    draw, out = tmp_path / "failures", tmp_path / "e.json"
    args = [str(run_dir), "--episodes", "8", "--out", str(out), "--draw-failures", str(draw)]
    assert main(args) == 0
    episodes = json.loads(out.read_text())["episodes"]
    failed = {i for i, e in enumerate(episodes) if not e["within_goal"]}
    assert failed  # a tiny run's episodes mostly fail
    drawn = {int(p.stem.rsplit("episode", 1)[1]) for p in draw.glob(f"{run_dir.name}_*.png")}
    assert drawn == failed
    # a folder with files in it is refused before anything runs
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--draw-failures:" in err and "not an empty folder" in err


def test_a_collected_summary_is_evaluated_from_its_actors_file(
    run: tuple[Path, dict], tmp_path: Path
) -> None:
    """``results/collect.sh`` copies a run's records and its actors' weights (``actors.pt``,
    no checkpoint): the summary reproduces every policy's test figures."""
    import os
    import subprocess
    import sys

    from omniexp.evaluate import ACTORS_FILE

    run_dir, metrics = run
    summary = tmp_path / "seed0"
    collect = Path(__file__).parents[1] / "results" / "collect.sh"
    env = {**os.environ, "PYTHON": sys.executable}
    subprocess.run(["bash", str(collect), str(run_dir), str(summary)], check=True, env=env)
    assert (summary / ACTORS_FILE).is_file() and not (summary / "checkpoints").exists()
    assert (summary / ACTORS_FILE).stat().st_size < 1_000_000  # three actors, no buffer
    for policy, prefix in (("best", "test_"), ("last", "last_test_"), ("target", "")):
        which = "last_target" if policy == "target" else policy
        prefix = prefix or "last_target_test_"
        out = tmp_path / f"{which}.json"
        assert main([str(summary), "--policy", which, "--out", str(out)]) == 0
        got = json.loads(out.read_text())["summary"]
        assert got == {k: metrics[f"{prefix}{k}"] for k in SUMMARY_KEYS}, which


def test_the_paper_episode_is_the_runs_own_reported_episode(tmp_path: Path) -> None:
    """``--paper-episode`` drives the shipped policy on the config's fixed episode: the run's
    own ``metrics.json`` figures of the paper's episode, in its own file; with
    ``--episodes-from`` another run's fixed episode (its start and target)."""
    paper = tmp_path / "paper"
    metrics = run_tiny(paper, "trainer.test_episodes=3")
    before = (paper / "metrics.json").read_bytes()
    assert main([str(paper), "--paper-episode"]) == 0
    record = json.loads((paper / "evaluation_paper_episode.json").read_text())
    [episode] = record["episodes"]
    assert record["paper_episode"] is True and record["seed"] is None
    assert episode["final_position_error"] == metrics["final_position_error"]
    assert episode["orientation_error_deg"] == metrics["orientation_error_deg"]
    assert episode["collision"] == metrics["collision"]
    assert (paper / "metrics.json").read_bytes() == before
    other = tmp_path / "turned"
    run_tiny(other, "trainer.test_episodes=3", "env.target=[8,8,45]", "env.start=[1.5,2,30]")
    assert main([str(paper), "--paper-episode", "--episodes-from", str(other)]) == 0
    name = f"evaluation_paper_episode_on_{tmp_path.name}_turned.json"
    [moved] = json.loads((paper / name).read_text())["episodes"]
    assert moved["target"][:2] == [8.0, 8.0] and moved["start"][:2] == [1.5, 2.0]
