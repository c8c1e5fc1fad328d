"""Portable mode (`portable=true`): a run's numbers the same on any x86-64 CPU with AVX2.

Each library below picks its code path from the CPU it runs on, and some of those paths
round differently (docs/reproducibility.md, measured by benchmarks/cpu_dependence.py).
Portable mode fixes every one of them to a path that any AVX2 CPU, Intel or AMD, runs
alike:

- torch's own kernels (ATen): its AVX2 build, not its AVX-512 one;
- torch's BLAS (MKL, the networks' matrix products): the COMPATIBLE branch of MKL's
  conditional numerical reproducibility, the one branch MKL runs alike on Intel and
  other CPUs (its AVX2 branch falls back to the CPU's own dispatch on AMD);
- numpy's BLAS (OpenBLAS, the envs' small matrix products): its Haswell kernels;
- numpy's own SIMD loops: AVX2 (its X86_V3 group), not AVX-512;
- the compiled SAC update (`compile=true`, inductor's C++ kernels): its vector code at
  AVX2 (inductor follows ATEN_CPU_CAPABILITY) and the compiler's `-march=haswell` for
  the rest, where it would take `-march=native`.

Left alone, as the same on every AVX2 CPU: numba's kernels (compiled for the host, but
without fastmath, so LLVM keeps their IEEE arithmetic on any target: compiled for a
generic x86-64 or a Haswell they gave the same numbers), MuJoCo (its wheel has one code
path, AVX, and no run-time dispatch), glibc's libm, which both call (its FMA variants,
taken on every AVX2 CPU), and oneDNN (no network here runs through it).

The libraries read these settings when they load, so they must be in the environment
when Python starts: `enter_portable` re-executes the recipe with them (the sweep and
Slurm start recipes as scripts, so it works there too); a recipe called in-process
(`main(argv)`, as the tests do) must be started with them instead (`portable_env`).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from torchrl_actionspaces.errors import InputError

PORTABLE_ENV = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "COMPATIBLE",
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "TORCHINDUCTOR_CPP_MARCH": "haswell",
}


def portable_env(environ: dict[str, str] | None = None) -> dict[str, str]:
    """`environ` (default: this process's) with the portable settings."""
    return {**(os.environ if environ is None else environ), **PORTABLE_ENV}


def initial_environment() -> dict[str, str] | None:
    """The environment this process was started with (Linux: /proc/self/environ; what
    the libraries read when they loaded), or None where it cannot be read."""
    try:
        raw = Path("/proc/self/environ").read_bytes()
    except OSError:
        return None
    pairs = (item.partition(b"=") for item in raw.split(b"\0") if item)
    return {key.decode(errors="replace"): value.decode(errors="replace") for key, _, value in pairs}


def portable_in_force() -> bool:
    """Whether this process started with every portable setting (see PORTABLE_ENV)."""
    start = initial_environment()
    if start is None:  # no record of the start: what the environment holds now
        start = dict(os.environ)
    return all(start.get(key) == value for key, value in PORTABLE_ENV.items())


def enter_portable(requested: bool, argv: list[str]) -> None:
    """With `requested`, make sure this process runs in portable mode: re-execute it with
    the settings when it did not start with them (only a recipe run as a script, whose
    command-line arguments are `argv`; a recipe called in-process raises InputError).
    Then check that torch took its AVX2 kernels."""
    if not requested:
        return
    if not portable_in_force():
        if list(argv) != sys.argv[1:]:
            raise InputError(
                "portable=true needs its settings in the environment when Python starts: "
                "run the recipe as a script, or start this process with "
                "torchrl_actionspaces.training.portable.portable_env()"
            )
        sys.stdout.flush()
        sys.stderr.flush()
        os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], portable_env())
    import torch

    capability = torch.backends.cpu.get_cpu_capability()
    if capability != "AVX2":
        raise InputError(f"portable=true: torch runs its {capability} kernels, not AVX2")
