"""Reruns on another machine: the CPU record, the study's lock and the rerun's comparison."""

import tomllib
from pathlib import Path

import numpy as np
import pytest
from packaging.requirements import Requirement

from torchrl_actionspaces.rerun import (
    cell_record,
    compare_episodes,
    newest,
    normalise,
    read_lock,
)
from torchrl_actionspaces.runs import cpu_info

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "docs" / "results" / "study"


def test_cpu_info_reads_the_model_and_its_vector_extensions(tmp_path):
    """The first processor's model name and its fma/avx* flags, in /proc/cpuinfo's order."""
    cpuinfo = tmp_path / "cpuinfo"
    first = "model name\t: AMD EPYC\nflags\t\t: fpu sse2 fma avx sse4a avx2 avx512f avx512_bf16\n"
    cpuinfo.write_text(f"processor\t: 0\n{first}\nprocessor\t: 1\nmodel name\t: other\n")
    assert cpu_info(cpuinfo) == {
        "model": "AMD EPYC",
        "vector_extensions": ["fma", "avx", "avx2", "avx512f", "avx512_bf16"],
    }
    assert cpu_info(tmp_path / "absent")["vector_extensions"] == []


def test_the_study_lock_pins_what_the_study_recorded():
    """The first study's lock: Python 3.11.7, the versions the results page records
    (MuJoCo 4.1.0, not a fresh install's 4.2.0), every line exact and said known or
    inferred, within pyproject.toml's ranges, and the whole of what the package needs."""
    lock = STUDY / "requirements.lock"
    python, pins = read_lock(lock)
    assert python == "3.11.7"
    recorded = {"torch": "2.13.0+cpu", "torchrl": "0.15.0", "tensordict": "0.15.7"}
    recorded |= {"mujoco": "4.1.0", "numba": "0.68.1", "numpy": "2.4.6"}
    assert {name: pins[name] for name in recorded} == recorded
    for line in lock.read_text().splitlines():
        if line.split("#")[0].strip():
            assert line.split("#")[1].strip().startswith(("known", "inferred")), line
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    for text in project["dependencies"]:
        requirement = Requirement(text)
        assert requirement.specifier.contains(pins[normalise(requirement.name)]), text


def test_a_committed_cell_names_its_commit_seeds_and_settings():
    """The rerun takes the commit from the cell's summaries, its five seeds, and the
    settings the sweep gave it from their config.yaml."""
    commit, seeds, settings = cell_record(STUDY / "sac" / "peg_insertion" / "impedance")
    assert commit == "c4e9c3c4d64bfa32f08447bb0dcbefd7c1791df2"
    assert seeds == [0, 1, 2, 3, 4]
    assert settings == ["profile=released", "stop_at_criterion=true", "exit_on_agent_stop=true"]
    assert newest({"d8acb08", "c4e9c3c"}) == "c4e9c3c"


def test_compare_episodes_counts_the_identical_leading_episodes():
    """Episodes after the rerun's last step are not compared; the first difference is
    named, and the largest score difference among episodes ending at the same step."""
    committed = (np.array([20, 40, 60, 80, 100]), np.array([0.1, 0.2, 0.3, 0.4, 0.5]))
    same = compare_episodes(committed, (committed[0][:3], committed[1][:3]))
    assert same == {
        "episodes": 3,
        "committed": 3,
        "identical_leading": 3,
        "max_score_difference": 0.0,
    }
    rerun = (np.array([20, 40, 60, 80]), np.array([0.1, 0.2, 0.35, 0.4]))
    differs = compare_episodes(committed, rerun)
    assert differs["identical_leading"] == 2 and differs["committed"] == 4
    assert differs["first_difference"] == {
        "episode": 2,
        "committed": [60, 0.3],
        "rerun": [60, 0.35],
    }
    assert differs["max_score_difference"] == pytest.approx(0.05)
