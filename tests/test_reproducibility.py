"""Reruns on another machine: the CPU record, the study's lock, the rerun's comparison and
portable mode (docs/reproducibility.md)."""

import csv
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch
from packaging.requirements import Requirement

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.tools.rerun import (
    cell_record,
    compare_episodes,
    newest,
    normalise,
    read_lock,
)
from torchrl_actionspaces.training import portable
from torchrl_actionspaces.training.portable import PORTABLE_ENV, enter_portable
from torchrl_actionspaces.training.runs import cpu_info

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "docs" / "results" / "study"
# each library's dispatch as on a CPU whose best vector extension is AVX2 (where this one
# has AVX-512; on an AVX2 CPU it is its own)
AVX2_HOST = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "NUMBA_CPU_NAME": "haswell",
    "NUMBA_CPU_FEATURES": "",
}
SHORT = {
    "ppo": ["num_envs=2", "frames_per_batch=512", "total_frames=1024"],
    "sac": ["learning_starts=100", "total_frames=300"],
}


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


def test_portable_mode_needs_its_settings_when_python_starts(monkeypatch):
    """In-process (a recipe's main called by a test) portable=true cannot re-execute:
    an InputError, unless the process started with the settings; setting them after the
    start does not count."""
    monkeypatch.setenv("TORCHRL_ACTIONSPACES_LATE", "1")
    start = portable.initial_environment()
    assert start["PATH"] == os.environ["PATH"] and "TORCHRL_ACTIONSPACES_LATE" not in start
    for key, value in PORTABLE_ENV.items():
        monkeypatch.setenv(key, value)
    monkeypatch.setattr(portable, "initial_environment", lambda: {})
    assert not portable.portable_in_force()
    with pytest.raises(InputError, match="when Python starts"):
        enter_portable(True, ["task=hammer"])
    enter_portable(False, ["task=hammer"])
    monkeypatch.setattr(portable, "initial_environment", lambda: dict(PORTABLE_ENV))
    assert portable.portable_in_force()


def portable_run(name: str, out: Path, extra_env: dict[str, str]) -> dict[str, np.ndarray]:
    """A short portable run of peg insertion with impedance as a script, started with
    `extra_env` (without the portable settings it re-executes itself); its episodes and
    its checkpoint's tensors."""
    env = {k: v for k, v in os.environ.items() if k not in PORTABLE_ENV and k not in AVX2_HOST}
    cmd = [sys.executable, str(ROOT / "recipes" / f"{name}.py"), *SHORT[name], "portable=true"]
    cmd += ["task=peg_insertion", "controller=impedance", "logger.backend=none"]
    cmd += ["progress=false", f"output_dir={out}"]
    subprocess.run(cmd, env={**env, **extra_env}, check=True, capture_output=True)
    seed_dir = out / "seed0"
    assert json.loads((seed_dir / "summary.json").read_text())["portable"] is True
    with open(seed_dir / "episodes.csv") as f:
        arrays = {"episodes": np.array(list(csv.reader(f))[1:], dtype=np.float64)}
    (checkpoint,) = (seed_dir / "checkpoints").glob("ckpt_*.pt")
    payload = torch.load(checkpoint, weights_only=False)
    for key, value in payload["agents"].items():
        arrays[key] = value.numpy()
    for index, state in payload["optim"]["state"].items():
        arrays |= {f"optim/{index}/{k}": v.numpy() for k, v in state.items()}
    return arrays


@pytest.mark.parametrize("name", ["ppo", "sac"])
def test_portable_run_is_the_same_with_every_library_on_its_avx2_path(tmp_path, name):
    """In portable mode a run gives the same episodes and parameters, bit for bit, with
    each CPU-dependent library forced to the path it takes on an AVX2 CPU (torch's
    kernels, MKL, oneDNN, OpenBLAS, numpy's loops, numba's code) as left to this CPU;
    the first run starts with the portable settings, the second re-executes itself."""
    native = portable_run(name, tmp_path / "native", PORTABLE_ENV)
    avx2 = portable_run(name, tmp_path / "avx2", AVX2_HOST)
    assert len(native["episodes"]) > 0
    assert native.keys() == avx2.keys()
    differ = [key for key in native if native[key].tobytes() != avx2[key].tobytes()]
    assert not differ
