"""``nox -s reproduce`` stays runnable: every sweep it names expands to jobs whose configs
compose and validate (a renamed preset or ablation step fails here, not three hours into the
session)."""

from __future__ import annotations

import importlib.util
from pathlib import PurePosixPath
from types import ModuleType

import pytest
from conftest import CONF, ROOT, sweep_jobs
from hydra import compose, initialize_config_dir

from omniexp.config import job_dir, register_resolvers, validate
from omniexp.runfiles import ADDED_KEYS, flatten_config


def load_noxfile() -> ModuleType:
    spec = importlib.util.spec_from_file_location("noxfile", ROOT / "noxfile.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


NOXFILE = load_noxfile()


@pytest.mark.parametrize(
    ("name", "module", "overrides"), NOXFILE.REPRODUCE, ids=[r[0] for r in NOXFILE.REPRODUCE]
)
def test_every_reproduce_job_composes_and_validates(
    name: str, module: str, overrides: list[str]
) -> None:
    assert module in ("omniexp.run", "omniexp.floor"), name
    expanded = sweep_jobs(overrides)
    assert expanded, name
    distinct = {tuple(o for o in job if not o.startswith("seed=")) for job in expanded}
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        for job in sorted(distinct):
            validate(compose("config", overrides=list(job)))


def test_best_sweeps_run_experiment_best_on_the_documented_layouts() -> None:
    sweeps = {name: overrides for name, _, overrides in NOXFILE.REPRODUCE}
    step = "ablation=a11_long_episodes"  # tests/test_report_ablation.py: this step is best
    assert step in sweeps["best"] and step in sweeps["best_layouts"]
    layouts = {int(job[-1].split("=")[1]) for job in sweep_jobs(sweeps["best_layouts"])}
    assert layouts == set(range(100, 120)) | set(range(126, 136))
    floor = {int(job[-1].split("=")[1]) for job in sweep_jobs(sweeps["floor"])}
    assert floor == layouts | {0}


#: Keys that change what a run prints, logs or saves, not what it learns (resume is exact
#: from any checkpoint step: tests/test_trainer.py).
COSMETIC = {"trainer.progress", "trainer.eval_images", "trainer.checkpoint_interval"}


@pytest.mark.parametrize(
    ("recipe", "folder"),
    [
        ("ANY_POSE_A0", "a0_base"),
        ("ANY_POSE_A1", "a1_curriculum"),
        ("ANY_POSE_A2", "a2_her"),
        ("ANY_POSE_A4", "a4_any_pose"),
        ("ANY_POSE_A8", "a8_16_robots"),
        ("ANY_POSE_A9", "a9_2m_robot_steps"),
        ("ANY_POSE_A10", "a10_sensing_4_within_4m"),
        ("ANY_POSE_A11", "a11_gamma_0995"),
        ("ANY_POSE_A12", "a12_critic_layer_norm"),
        ("ANY_POSE_A13", "a13_sense_walls"),
        ("ANY_POSE_A14", "a14_policy_noise_005"),
        ("ANY_POSE_A15", "a15_goal_band_1deg"),
        ("ANY_POSE_A17", "a17_gamma_098"),
        ("ANY_POSE_A18", "a18_near_target_penalty"),
        ("ANY_POSE_A20", "a20_n_step_3"),
        ("ANY_POSE_A21", "a21_n_step_5"),
        ("ANY_POSE_A22", "a22_sense_walls"),
        ("ANY_POSE_A23", "a23_buffer_3m"),
        ("ANY_POSE_A24", "a24_critic_256x256"),
        ("ANY_POSE_A27", "a27_batch_256"),
        ("ANY_POSE_A28", "a28_sense_walls"),
        ("ANY_POSE_A28", "a49_sense_walls_vote"),  # row a49: the same recipe at five seeds
        ("ANY_POSE_A29", "a29_path_distance"),
        ("ANY_POSE_A30", "a30_crash_progress"),
        ("ANY_POSE_A31", "a31_path_direction"),
        ("ANY_POSE_A32", "a32_clearance"),
        ("ANY_POSE_A33", "a33_sac"),
        ("ANY_POSE_A34", "a34_line_of_sight"),
        ("ANY_POSE_A35", "a35_budget_2m"),
        ("ANY_POSE_A36", "a36_preactivation_penalty"),
        ("ANY_POSE_A37", "a37_preactivation_sense_walls"),
        ("ANY_POSE_A39", "a39_actor_256x256"),
        ("ANY_POSE_A40", "a40_search_target"),
        ("ANY_POSE_A41", "a41_unsafe_300"),
        ("ANY_POSE_A42", "a42_unsafe_300_sense_walls"),
        ("ANY_POSE_A43", "a43_sense_ahead"),
        ("ANY_POSE_A44", "a44_trained_in_filter"),
        ("ANY_POSE_A45", "a45_intervention_penalty"),
        ("ANY_POSE_A46", "a46_actor_every_update"),
        ("ANY_POSE_A47", "a47_distance_curriculum"),
        ("ANY_POSE_A51", "a51_tight_tasks"),
        ("ANY_POSE_A27", "a50_second_vote"),  # row a50: the preset at seeds 5-9
    ],
)
def test_any_pose_row_recipes_compose_the_committed_runs_configs(recipe: str, folder: str) -> None:
    """experiment=any_pose plus a row's overrides (noxfile) is the config the row's committed
    run (results/any_pose) trained with, although the preset has moved on since."""
    from omegaconf import OmegaConf

    register_resolvers()  # the schemas, also when this test runs alone
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("config", overrides=["experiment=any_pose", *getattr(NOXFILE, recipe)])
    now = flatten_config(OmegaConf.to_container(cfg, resolve=True))
    first_seed = min((ROOT / "results" / "any_pose" / folder).glob("seed*"))
    ran = OmegaConf.load(first_seed / "resolved_config.yaml")
    then = flatten_config(OmegaConf.to_container(ran))
    for key in sorted(set(now) | set(then)):
        if key in COSMETIC or key == "seed":
            continue
        if key not in then:
            assert key in ADDED_KEYS and now[key] == ADDED_KEYS[key], key
        else:
            assert now.get(key) == then[key], key


def test_robustness_rows_find_their_runs() -> None:
    """Each random-start row's glob matches exactly the job folders of the sweeps written to
    its folder (Hydra's ``override_dirname``: sorted overrides but the seed)."""
    folders: dict[str, set[str]] = {}
    for name, _, overrides in NOXFILE.REPRODUCE:
        for job in sweep_jobs(overrides):
            seed = next((o.split("=")[1] for o in job if o.startswith("seed=")), "0")
            rest = ",".join(sorted(o for o in job if not o.startswith("seed=")))
            folders.setdefault(NOXFILE.SWEEP_FOLDER.get(name, name), set()).add(job_dir(rest, seed))
    expected = {
        "best, layout 0, seeds 0-9": 10,
        "best, layouts 126-135": 10,
        "best, layouts 100-109": 10,
        "best, layouts 110-119": 10,
        "step 10, layout 0, seeds 0-9": 10,
        "step 10, layouts 100-109": 10,
        "step 10, layouts 110-119": 10,
    }
    found = {
        row: len([f for f in folders[folder] if PurePosixPath(f).match(pattern)])
        for row, folder, pattern in NOXFILE.ROBUSTNESS
    }
    assert found == expected
