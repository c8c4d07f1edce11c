"""Sweep job folder names: long override strings are cut with a distinguishing hash."""

from __future__ import annotations

from omniexp.config import MAX_JOB_DIR_NAME, job_dir


def test_long_override_folder_names_are_cut_with_a_distinguishing_hash() -> None:
    base = ",".join(f"reward.term_{i}.coefficient={i}" for i in range(20))
    a, b = job_dir(base + ",x=1", 3), job_dir(base + ",x=2", 3)
    name_a, seed_a = a.split("/")
    assert seed_a == "seed=3" and len(name_a.encode()) <= MAX_JOB_DIR_NAME
    assert a != b
    assert job_dir("agent=td3", 0) == "agent=td3/seed=0"
