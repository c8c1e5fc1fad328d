"""Which library's CPU dispatch changes a rollout or an update (docs/reproducibility.md).

    python benchmarks/cpu_dependence.py --out /tmp/cpu_dependence [--probes rollout,sac,ppo]
        [--settings native,aten_avx2,...] [--portable]

Each setting is a set of environment variables that forces one library to a lower code
path than this CPU's own (`SETTINGS`); each probe runs in a fresh process under it:
`rollout` is 200 steps of make_env("peg_insertion", "impedance", num_envs=16, seed=0)
with fixed actions, `sac` and `ppo` a short recipe run on the same cell (600 and 4,096
steps, so 500 gradient steps and two PPO updates). Every probe is compared bit for bit
against the same probe under `native`: the rollout's every observation, reward and
flag; a run's episodes (end step, score, return) and its checkpoint's tensors (networks,
optimiser). Prints the table, with each probe's CPU seconds. With --portable every
probe runs with `portable=true` settings too (torchrl_actionspaces/training/portable.py), so
that the table says whether portable mode hides each library's dispatch.

    python benchmarks/cpu_dependence.py --speed 3

times portable mode instead: the CPU seconds of training SAC for 2,000 steps and PPO
for 16,384 on the same cell, native and portable, the median of 3 runs each.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from torchrl_actionspaces.training.portable import PORTABLE_ENV

ROOT = Path(__file__).resolve().parents[1]
CELL = ("task=peg_insertion", "controller=impedance", "logger.backend=none", "progress=false")
PROBES = {
    "rollout": None,
    "sac": ["recipes/sac.py", *CELL, "total_frames=600"],
    "ppo": ["recipes/ppo.py", *CELL, "total_frames=4096"],
}
# the speed probes: longer runs of the same cell (a later key=value wins)
SPEED = {
    "sac": [*PROBES["sac"], "total_frames=2000"],
    "ppo": [*PROBES["ppo"], "total_frames=16384"],
}
TIMED = """import importlib.util, sys, time
spec = importlib.util.spec_from_file_location("recipe", sys.argv[1])
recipe = importlib.util.module_from_spec(spec)
spec.loader.exec_module(recipe)
tic = time.process_time()
recipe.main(sys.argv[2:])
print(time.process_time() - tic)"""
# numpy 2.4's feature groups: X86_V4 is AVX-512 (F, CD, VL, BW, DQ), X86_V3 AVX2 + FMA
SETTINGS: dict[str, dict[str, str]] = {
    "native": {},
    "aten_avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "aten_default": {"ATEN_CPU_CAPABILITY": "default"},
    "mkl_avx2": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "mkl_cnr_compatible": {"MKL_CBWR": "COMPATIBLE"},
    "onednn_avx2": {"ONEDNN_MAX_CPU_ISA": "AVX2"},
    # a named CPU alone keeps the host's features (AVX-512 here): "" gives the CPU's own
    "numba_haswell": {"NUMBA_CPU_NAME": "haswell", "NUMBA_CPU_FEATURES": ""},
    "numba_generic": {"NUMBA_CPU_NAME": "generic"},
    "numpy_avx2": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"},
    "numpy_baseline": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"},
    "openblas_haswell": {"OPENBLAS_CORETYPE": "Haswell"},
    "libm_no_fma": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA"},
}


def rollout_probe(path: Path) -> None:
    """200 steps of 16 peg-insertion worlds under impedance control, fixed actions; every
    observation, reward and flag into `path` (an npz)."""
    import torch

    from torchrl_actionspaces import make_env

    torch.set_num_threads(1)
    env = make_env("peg_insertion", "impedance", num_envs=16, seed=0)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    rng = np.random.default_rng(0)
    actions = torch.as_tensor(rng.uniform(-1.0, 1.0, (200, 16, low.shape[-1])), dtype=low.dtype)
    actions = low + (high - low) * (actions + 1) / 2
    step = iter(actions)

    def policy(td):
        return td.set("action", next(step))

    trajectory = env.rollout(200, policy, break_when_any_done=False)
    leaves = trajectory.flatten_keys("/").to_dict()
    np.savez(path, **{key: value.numpy() for key, value in leaves.items()})


def run_probe(probe: str, env: dict[str, str], out: Path, portable: bool) -> float:
    """Run `probe` in a fresh process with `env` added; its CPU seconds."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    if probe == "rollout":
        cmd = [sys.executable, __file__, "--rollout-into", str(out / "rollout.npz")]
        env = {**env, **PORTABLE_ENV} if portable else env  # as a portable recipe re-executes
    else:
        cmd = [sys.executable, str(ROOT / PROBES[probe][0]), *PROBES[probe][1:]]
        cmd += [f"output_dir={out / probe}", "overwrite=true"]
        cmd += ["portable=true"] if portable else []
    subprocess.run(cmd, env={**os.environ, **env}, cwd=ROOT, check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def digest(probe: str, out: Path) -> dict[str, np.ndarray]:
    """What a probe computed, as named arrays."""
    if probe == "rollout":
        return dict(np.load(out / "rollout.npz"))
    import torch

    seed_dir = out / probe / "seed0"
    with open(seed_dir / "episodes.csv") as f:
        rows = list(csv.reader(f))[1:]
    arrays = {"episodes": np.array(rows, dtype=np.float64)}
    (checkpoint,) = (seed_dir / "checkpoints").glob("ckpt_*.pt")
    payload = torch.load(checkpoint, weights_only=False)
    for part in ("agents", "optim"):
        flat = payload[part] if part == "agents" else payload[part]["state"]
        for key, value in _tensors(flat, part):
            arrays[key] = value.numpy()
    return arrays


def _tensors(tree, prefix: str):
    if hasattr(tree, "numpy") and hasattr(tree, "dtype"):
        yield prefix, tree.detach().float() if tree.dtype.is_floating_point else tree
    elif isinstance(tree, dict):
        for key, value in tree.items():
            yield from _tensors(value, f"{prefix}/{key}")


def compare(native: dict[str, np.ndarray], other: dict[str, np.ndarray]) -> str:
    """Whether `other` is the same as `native`, bit for bit, or where and how far not."""
    differ = [k for k in native if native[k].tobytes() != other[k].tobytes()]
    if not differ:
        return "same"
    worst = max(float(np.nanmax(np.abs(native[k] - other[k]))) for k in differ)
    return f"differs ({len(differ)}/{len(native)} arrays, max |diff| {worst:.1e})"


def fingerprint(arrays: dict[str, np.ndarray]) -> str:
    sha = hashlib.sha256()
    for key in sorted(arrays):
        sha.update(key.encode() + arrays[key].tobytes())
    return sha.hexdigest()[:12]


def time_training(probe: str, portable: bool, out: Path) -> float:
    """CPU seconds of one speed probe's training (the recipe's main: imports excluded),
    native or portable."""
    script, *args = SPEED[probe]
    env = {k: v for k, v in os.environ.items() if k not in PORTABLE_ENV}
    args += [f"output_dir={out}", "overwrite=true", f"portable={str(portable).lower()}"]
    done = subprocess.run(
        [sys.executable, "-c", TIMED, str(ROOT / script), *args],
        env={**env, **PORTABLE_ENV} if portable else env,
        capture_output=True,
        text=True,
        check=True,
    )
    return float(done.stdout.split()[-1])


def speed(repeats: int, out: Path) -> None:
    """Print the median CPU seconds of `repeats` runs of each speed probe, native and
    portable alternating (after one unmeasured run of each, which fills numba's cache)."""
    for probe in SPEED:
        times: dict[bool, list[float]] = {False: [], True: []}
        for k in range(repeats + 1):
            for portable in (False, True):
                seconds = time_training(probe, portable, out / f"speed_{probe}_{portable}")
                if k:
                    times[portable].append(seconds)
        native, portable = (float(np.median(times[p])) for p in (False, True))
        print(
            f"{probe}: native {native:.1f} s, portable {portable:.1f} s CPU "
            f"(x{portable / native:.2f}; runs {times[False]} and {times[True]})",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("/tmp/cpu_dependence"))
    parser.add_argument("--probes", default="rollout,sac,ppo")
    parser.add_argument("--settings", default=",".join(SETTINGS))
    parser.add_argument("--portable", action="store_true")
    parser.add_argument("--speed", type=int, metavar="REPEATS", help="time portable mode instead")
    parser.add_argument("--rollout-into", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.rollout_into:
        return rollout_probe(args.rollout_into)
    if args.speed:
        return speed(args.speed, args.out)
    probes, names = args.probes.split(","), args.settings.split(",")
    if names[0] != "native":
        names.insert(0, "native")
    results: dict[str, dict[str, str]] = {}
    for name in names:
        env = dict(SETTINGS[name])
        # numba caches per CPU name, but one cache per numba setting keeps runs apart
        env["NUMBA_CACHE_DIR"] = str(args.out / "numba_cache" / env.get("NUMBA_CPU_NAME", "host"))
        results[name] = {}
        for probe in probes:
            out = args.out / name
            out.mkdir(parents=True, exist_ok=True)
            tic = time.monotonic()
            cpu = run_probe(probe, env, out, args.portable)
            arrays = digest(probe, out)
            verdict = (
                fingerprint(arrays)
                if name == "native"
                else compare(digest(probe, args.out / "native"), arrays)
            )
            results[name][probe] = f"{verdict} [{cpu:.0f} s CPU]"
            print(
                f"{name:20s} {probe:8s} {verdict} ({cpu:.1f} s CPU, "
                f"{time.monotonic() - tic:.1f} s wall)",
                flush=True,
            )
    (args.out / "table.json").write_text(json.dumps(results, indent=2))
    print("\n| setting | " + " | ".join(probes) + " |")
    print("|---|" + "---|" * len(probes))
    for name, row in results.items():
        print(f"| {name} | " + " | ".join(row[p] for p in probes) + " |")


if __name__ == "__main__":
    main()
