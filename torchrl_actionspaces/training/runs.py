"""What every recipe run shares: its directories, loggers, checkpoints, summaries, stop signal.

A recipe process trains K agents, one per seed. Each seed has its own directory
`output_dir/seed<k>` holding `config.yaml`, the logger's files, `checkpoints/` (that
agent's slice of every component, the last two, written atomically), `episodes.csv`
(end step, score, return of every finished episode: the learning curve) and, when its
run ends, `summary.json`; `run.lock` is held by the process training the seed, so that a
second run on it (another sweep on the same root, say) stops with an error instead of
writing over it. Resuming stacks the seeds' checkpoints of the newest frame count they
all have.

A checkpoint holds tensors and plain data only (dicts, lists, tuples, numbers, strings,
None: numpy arrays are stored as tensors, TensorDicts as dicts) and is read with
`torch.load(weights_only=True)`, so that reading one runs no code from it; one holding
numpy arrays or TensorDicts is refused until `tools.convert_checkpoints` rewrites it.
A checkpoint without the worlds' physics state resumes them from fresh resets (the one
other form read).

A new run (neither `resume` nor `overwrite`) into a seed directory that already holds a
run (its summary, episodes or checkpoints: `run_files`) is refused, so that nothing is
overwritten by mistake; `overwrite` deletes what the directory held before the run starts.
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
import pickle
import platform
import random
import shutil
import signal
import socket
import subprocess
import time
import warnings
import zipfile
from pathlib import Path
from typing import IO, Any

import numpy as np
import torch
import yaml
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from tqdm import tqdm

from torchrl_actionspaces.algorithms.ensemble import PerAgent, agent_slice, stack_agents
from torchrl_actionspaces.errors import (
    CorruptFileError,
    InputError,
    MissingInputError,
    check_positive,
    optional_module,
)
from torchrl_actionspaces.records.episodes import NAMES
from torchrl_actionspaces.records.measure import EpisodeTracker
from torchrl_actionspaces.training.portable import portable_in_force

LOGGER_BACKENDS = ("csv", "wandb", "none")
KEEP_CHECKPOINTS = 2
LOCK_NAME = "run.lock"  # in a seed directory: held by the process training that seed
POSTFIX_INTERVAL_S = 0.5  # the progress bar's scores, at most this often (SAC: every step)


class RunInUseError(InputError):
    """A seed directory is being trained by another process."""


def lock_run_dir(seed_dir: Path) -> IO[str]:
    """Hold `seed_dir/run.lock` exclusively (flock; the system releases it when the
    process ends, however it ends) and write who holds it; RunInUseError naming the
    holder when another process does. Keep the returned file open while training."""
    seed_dir.mkdir(parents=True, exist_ok=True)
    handle = open(seed_dir / LOCK_NAME, "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "another process"
        handle.close()
        raise RunInUseError(
            f"{seed_dir} is being trained by {holder}; two runs must not write one seed "
            "(wait for it, or stop it: it checkpoints on SIGTERM)"
        ) from None
    except OSError as error:  # a file system without flock (Lustre without -o flock, say)
        warnings.warn(
            f"cannot lock {handle.name} ({error}); nothing stops a second run on this seed",
            stacklevel=2,
        )
    handle.seek(0)
    handle.truncate()
    handle.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
    handle.flush()
    return handle


# with checkpoints/, what of a run a seed directory holds that a new run would lose (a
# config.yaml alone is the settings of a run that stopped before its first checkpoint)
RUN_FILES = ("summary.json", *NAMES)


def run_files(seed_dir: Path) -> list[str]:
    """What of a run `seed_dir` holds: its summary, episodes and checkpoints."""
    held = [name for name in RUN_FILES if (seed_dir / name).exists()]
    checkpoints = sorted((seed_dir / "checkpoints").glob("ckpt_*.pt"))
    return held + [f"checkpoints/{p.name}" for p in checkpoints]


def clear_run_dir(seed_dir: Path) -> None:
    """Delete everything in `seed_dir` but its lock (held by this process)."""
    for path in seed_dir.iterdir():
        if path.name == LOCK_NAME:
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()


def run_dir_holder(seed_dir: Path) -> str | None:
    """Who holds `seed_dir`'s lock (see `lock_run_dir`), or None when no process does."""
    try:
        handle = open(seed_dir / LOCK_NAME)
    except FileNotFoundError:
        return None
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return handle.read().strip() or "another process"
        except OSError:  # no flock on this file system: nobody can be seen holding it
            return None
        fcntl.flock(handle, fcntl.LOCK_UN)
        return None


def make_logger(
    backend: str,
    output_dir: Path,
    exp_name: str,
    project: str,
    *,
    group: str | None = None,
    name: str | None = None,
    config: dict[str, Any] | None = None,
):
    """A TorchRL logger writing into `output_dir`, or None. wandb runs strictly offline,
    one run per call (several can be open in one process: one per seed), named `name`
    (default `exp_name`) in `group`, with `config` as its hyperparameters, and without
    capturing the console (its output.log): a process's lines are all its seeds'."""
    if backend == "none":
        return None
    if backend == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name, log_dir=str(output_dir))
    if backend == "wandb":
        os.environ["WANDB_MODE"] = "offline"
        os.environ.setdefault("WANDB_SILENT", "true")
        wandb = optional_module("wandb", "wandb", "logger.backend=wandb")
        from torchrl.record.loggers import WandbLogger

        return WandbLogger(
            exp_name,
            offline=True,
            save_dir=str(output_dir),
            project=project,
            name=name or exp_name,
            group=group,
            config=config,
            reinit="create_new",
            settings=wandb.Settings(console="off"),
        )
    raise InputError(f"unknown logger.backend {backend!r}; valid: {', '.join(LOGGER_BACKENDS)}")


def rng_state() -> dict[str, Any]:
    """Python, numpy and torch global RNG states (numpy's MT19937 key as a uint32 tensor)."""
    return {
        "python": random.getstate(),
        "numpy": to_plain(np.random.get_state()),
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    name, key, *rest = state["numpy"]
    np.random.set_state((name, key.numpy(), *rest))
    torch.set_rng_state(state["torch"])


def to_plain(value: Any) -> Any:
    """`value` with every numpy array as a tensor (same dtype and values, memory shared)
    and every TensorDict as its nested dict of tensors, inside dicts, lists and tuples."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value)
    if isinstance(value, TensorDictBase):
        return value.to_dict()
    if isinstance(value, dict):
        return type(value)((key, to_plain(item)) for key, item in value.items())
    if isinstance(value, list | tuple):
        return type(value)(to_plain(item) for item in value)
    return value


def refusal(error: pickle.UnpicklingError) -> str:
    """What `torch.load(weights_only=True)` refused to build, from its error's message."""
    found = str(error).partition("WeightsUnpickler error: ")[2].strip()
    return found.split(" was not an allowed")[0].split("\n")[0].strip() or "an object"


CONVERT_COMMAND = "python -m torchrl_actionspaces.tools.convert_checkpoints"


class UnsafeCheckpointError(InputError):
    """A checkpoint holds objects other than tensors and plain data."""


class CorruptCheckpointError(CorruptFileError):
    """A checkpoint file is damaged (truncated, overwritten): no checkpoint can be read
    from it."""


def load_checkpoint(path: Path) -> dict[str, Any]:
    """The payload of checkpoint `path`, read with `torch.load(weights_only=True)`:
    tensors and plain data only, nothing in the file is run. UnsafeCheckpointError when
    it holds other objects (a checkpoint from before checkpoints became plain data, or a
    hostile one); CorruptCheckpointError when it is damaged (truncated, random bytes,
    not torch.save's zip archive, a pickle stream that does not parse)."""
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive, its index at the end
        raise CorruptCheckpointError(
            f"{path} is corrupt: not a checkpoint (torch.save's zip archive), or cut short"
        )
    try:
        return torch.load(path, weights_only=True)
    except pickle.UnpicklingError as error:
        found = refusal(error)
        if found.startswith("Unsupported operand"):  # not a pickle stream: damaged
            raise CorruptCheckpointError(
                f"{path} is corrupt: its data does not parse ({found})"
            ) from None
        raise UnsafeCheckpointError(
            f"{path} holds not only tensors and plain data ({found}) and is not loaded: "
            "unpickling it could run code from it. If it is a checkpoint of this project "
            "written before checkpoints became plain data, rewrite it with "
            f"`{CONVERT_COMMAND} {path.parent.parent}` (which reads only the tensors, "
            "numpy arrays and TensorDicts such checkpoints held)"
        ) from None
    except Exception as error:  # a damaged archive: torch's RuntimeError, EOFError, ...
        raise CorruptCheckpointError(
            f"{path} is corrupt: {type(error).__name__}: {str(error).splitlines()[0]}"
        ) from None


def stable_mask(unstable: torch.Tensor, values: dict[str, torch.Tensor]) -> torch.Tensor:
    """Which transitions may enter a loss or a replay buffer: not flagged `unstable` by
    the env (MuJoCo divergence, shape [K, ...] per agent) and with every value finite
    (each of `values` shaped like `unstable` plus feature dimensions)."""
    keep = ~unstable
    for value in values.values():
        keep &= torch.isfinite(value).reshape(*keep.shape, -1).all(-1)
    return keep


def optimizer_template(optim: torch.optim.Optimizer, saved: dict) -> dict:
    """`optim`'s state_dict with the per-parameter state that `saved` (an agent's slice of
    it) holds, to stack agents' checkpoints into: a fresh optimiser has none, so its own
    state_dict cannot say which entries are per agent. That of a copy over copies of the
    parameters after one step with zero gradients (on the parameters `saved` has state
    for: those that had gradients); `optim` itself is not touched."""
    groups, index = [], 0
    for group in optim.param_groups:
        params = [p.detach().clone().requires_grad_(True) for p in group["params"]]
        for p in params:
            p.grad = torch.zeros_like(p) if index in saved["state"] else None
            index += 1
        groups.append({**group, "params": params})
    twin = type(optim)(groups)
    twin.step()
    return twin.state_dict()


def checkpoint_frame_counts(seed_dir: Path) -> set[int]:
    """The frame counts of a seed directory's checkpoints (checkpoints/ckpt_<frames>.pt)."""
    return {int(p.stem.removeprefix("ckpt_")) for p in (seed_dir / "checkpoints").glob("ckpt_*.pt")}


def code_version() -> str:
    """The git commit of this package's checkout (with "+dirty" when it has uncommitted
    changes), or the installed package's version outside a checkout."""
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
        )
    except OSError:
        commit = None
    if commit is None or commit.returncode != 0:
        from importlib.metadata import version

        return version("torchrl-actionspaces")
    return commit.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def cpu_info(cpuinfo: Path = Path("/proc/cpuinfo")) -> dict[str, Any]:
    """The CPU a run computes on: its model name and vector extensions (the fma, avx,
    avx2 and avx512* flags of `cpuinfo`'s first processor, in its order), on which the
    numbers of a run that is not portable depend (docs/reproducibility.md). Outside
    Linux, the platform's processor string and no extensions."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        return {"model": platform.processor() or platform.machine(), "vector_extensions": []}
    fields: dict[str, str] = {}
    for line in text.split("\n\n")[0].splitlines():
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    flags = fields.get("flags", "").split()
    return {
        "model": fields.get("model name", platform.machine()),
        "vector_extensions": [f for f in flags if f == "fma" or f.startswith("avx")],
    }


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class Summaries(list):
    """Each seed's summary, as a recipe's `main` returns them, and the exit status of the
    process: 0, or 128 + the number of the signal that stopped the run (130 for SIGINT,
    143 for SIGTERM, as a shell reports a process a signal ended), so that
    `train && next` does not go on after an interrupted run (`cli.run_cli`)."""

    exit_status: int = 0


class EnvState:
    """The checkpointable state of a training env, per agent block of worlds, as a
    component for AgentRuns: each block's generator (start states, task randomisation),
    its worlds (`ArmTaskEnv.world_state`: physics, episode step counts, flags; its
    arrays as tensors) and the rows of the in-process collector's carried TensorDict
    (as a dict: the observation the next step acts on, the episode returns so far); and
    the transforms' state (observation normalisation, which runs only with one agent).
    Loaded into the env after the collector's first reset, it continues every episode
    where the checkpoint left it.

    Args:
        env: the training env.
        collector: the Collector stepping `env` in this process; None with worker
            processes (their worlds are not checkpointed: they start afresh on resume).
    """

    def __init__(self, env: TransformedEnv, collector: Collector | None = None) -> None:
        self.env, self.collector = env, collector

    def _blocks(self, num_agents: int) -> list[range]:
        size = self.env.base_env.num_envs // num_agents
        return [range(k * size, (k + 1) * size) for k in range(num_agents)]

    def state_dict(self) -> dict:
        base = self.env.base_env
        rngs = base.rng_state()
        state = {
            "rng": PerAgent(rngs),
            "transform": PerAgent([self.env.transform.state_dict()] * len(rngs)),
        }
        if self.collector is not None:
            blocks = self._blocks(len(rngs))
            # the carrier (TorchRL has no public accessor) holds the next step's input;
            # its trajectory ids are the collector's own bookkeeping, not the episodes'
            carried = self.collector._carrier.exclude("collector")
            state["worlds"] = PerAgent([to_plain(base.world_state(block)) for block in blocks])
            state["carried"] = PerAgent(
                [to_plain(carried[block.start : block.stop].clone()) for block in blocks]
            )
        return state

    def load_state_dict(self, state: dict) -> None:
        base = self.env.base_env
        base.set_rng_state(list(state["rng"]))
        self.env.transform.load_state_dict(state["transform"][0])
        if self.collector is not None and "worlds" in state:  # else the worlds start afresh
            blocks = self._blocks(len(state["rng"]))
            for block, worlds in zip(blocks, state["worlds"], strict=True):
                base.set_world_state(block, {key: value.numpy() for key, value in worlds.items()})
            carried = [
                TensorDict(rows, batch_size=[len(block)])
                for block, rows in zip(blocks, state["carried"], strict=True)
            ]
            self.collector._carrier.update(torch.cat(carried))


def _template(component: Any, saved: Any) -> Any:
    """The state to stack agents' slices of `component` (`saved`: the first's) into."""
    if isinstance(component, torch.optim.Optimizer):
        return optimizer_template(component, saved)
    template = component.state_dict()
    if isinstance(component, EnvState):  # the parts the checkpoint holds (worlds or not)
        return {key: value for key, value in template.items() if key in saved}
    return template


class AgentRuns:
    """The bookkeeping of one recipe process training one agent per seed.

    Args:
        cfg: the full recipe config (task, controller, total_frames, output_dir, resume,
            checkpoint_interval, stop_at_criterion, progress, window, criterion, logger).
        algorithm: a registered algorithm's name.
        seeds: one seed per agent, in the agents' order.
    """

    def __init__(self, cfg: dict[str, Any], algorithm: str, seeds: list[int]) -> None:
        if cfg["logger"]["backend"] not in LOGGER_BACKENDS:
            raise InputError(
                f"unknown logger.backend {cfg['logger']['backend']!r}; "
                f"valid: {', '.join(LOGGER_BACKENDS)}"
            )
        check_positive(cfg, "total_frames", "checkpoint_interval")
        self.cfg, self.algorithm, self.seeds = cfg, algorithm, list(seeds)
        self.num_agents = len(self.seeds)
        if not cfg["output_dir"]:
            raise InputError("output_dir is not set (a recipe's config sets the cell's own)")
        self.dir = Path(cfg["output_dir"])
        self.seed_dirs = [self.dir / f"seed{seed}" for seed in self.seeds]
        overwrite = bool(cfg.get("overwrite"))
        if cfg["resume"] and not self._common_frames():  # before a directory is made
            raise MissingInputError(
                f"resume=true but {', '.join(str(d / 'checkpoints') for d in self.seed_dirs)} "
                "hold no checkpoint of a frame count common to all seeds"
            )
        if not cfg["resume"] and not overwrite:
            self._refuse_held_runs()
        self._locks = [lock_run_dir(seed_dir) for seed_dir in self.seed_dirs]
        if overwrite and not cfg["resume"]:
            for seed_dir in self.seed_dirs:
                clear_run_dir(seed_dir)
        self.exp_names = [
            f"{algorithm}_{cfg['task']}_{cfg['controller']}_seed{seed}" for seed in self.seeds
        ]
        self.loggers: list = [None] * self.num_agents
        if not cfg["resume"]:  # a resumed run writes them once its checkpoints have loaded
            self._open()
        also = tuple(cfg.get("also_windows") or ())
        self.trackers = [EpisodeTracker(cfg["window"], cfg["criterion"], also) for _ in self.seeds]
        self.frames = 0  # environment steps per agent
        self.finished = [False] * self.num_agents  # summary written, no more bookkeeping
        self.summaries = Summaries([None] * self.num_agents)
        self.wall_time_s = 0.0
        self._start = time.monotonic()
        self._last_checkpoint = 0
        self.stop_requested = False
        self.code = code_version()  # the commit each summary records, and the CPU
        self.cpu = cpu_info()
        self.portable = portable_in_force()  # started with every portable setting
        self.regrouping = False  # exiting so that the sweep resumes the rest as fewer agents
        self._progress: tqdm | None = None
        self._postfix_time = -np.inf  # when the bar's scores were last written

    def _refuse_held_runs(self) -> None:
        """InputError when a seed directory of this new run already holds a run."""
        for seed_dir in self.seed_dirs:
            held = run_files(seed_dir)
            if not held:
                continue
            shown = ", ".join(held[:3]) + (", ..." if len(held) > 3 else "")
            if any(name.startswith("checkpoints/") for name in held):
                choices = "continue it with resume=true, replace it with overwrite=true"
            else:
                choices = "it has no checkpoint to continue from: replace it with overwrite=true"
            raise InputError(
                f"{seed_dir} holds a run ({shown}); {choices}, or give another output_dir"
            )

    def _open(self) -> None:
        """Write each seed's config.yaml and start its logger."""
        for k, (seed, seed_dir) in enumerate(zip(self.seeds, self.seed_dirs, strict=True)):
            (seed_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
            config = {"algorithm": self.algorithm, **self.cfg, "seed": seed, "seeds": self.seeds}
            with open(seed_dir / "config.yaml", "w") as f:
                yaml.safe_dump(config, f, sort_keys=False)
            self.loggers[k] = make_logger(
                self.cfg["logger"]["backend"],
                seed_dir,
                self.exp_names[k],
                self.cfg["logger"]["project"],
                group=f"{self.algorithm}/{self.cfg['task']}/{self.cfg['controller']}",
                name=f"seed{seed}",
                config=config,
            )

    @property
    def active(self) -> list[int]:
        """Indices of the agents still training."""
        return [k for k in range(self.num_agents) if not self.finished[k]]

    @property
    def done(self) -> bool:
        return not self.active or self.frames >= self.cfg["total_frames"]

    # --- interruption ------------------------------------------------------------------
    def install_signal_handlers(self) -> None:
        """SIGINT / SIGTERM ask the loop to checkpoint and stop at the next batch; the
        process then exits 128 + the signal's number (`Summaries.exit_status`)."""

        def handler(signum, frame):
            if self.stop_requested:
                raise KeyboardInterrupt
            self.stop_requested = True
            self.summaries.exit_status = 128 + signum
            tqdm.write(f"signal {signal.Signals(signum).name}: checkpointing, then stopping")

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)

    # --- checkpoints -------------------------------------------------------------------
    def checkpoints(self, k: int) -> list[Path]:
        """Agent k's checkpoint files, oldest first."""
        return sorted((self.seed_dirs[k] / "checkpoints").glob("ckpt_*.pt"))

    def _common_frames(self) -> list[int]:
        """Frame counts for which every seed has a checkpoint, newest first."""
        common = None
        for k in range(self.num_agents):
            frames = checkpoint_frame_counts(self.seed_dirs[k])
            common = frames if common is None else common & frames
        return sorted(common or (), reverse=True)

    def save_checkpoint(self, components: dict[str, Any], agents: list[int] | None = None) -> None:
        """Write each agent's slice of every component's state_dict (agents, optimiser,
        generators, replay buffer, env generators), with its counters and the global RNG
        states, atomically into its seed directory; keep the last two per seed."""
        self.wall_time_s += time.monotonic() - self._start
        self._start = time.monotonic()
        states = {name: component.state_dict() for name, component in components.items()}
        for k in self.active if agents is None else agents:
            payload = {
                **{name: agent_slice(state, k) for name, state in states.items()},
                "frames": self.frames,
                "wall_time_s": self.wall_time_s,
                "tracker": self.trackers[k].state_dict(),
                "rng": rng_state(),
            }
            path = self.seed_dirs[k] / "checkpoints" / f"ckpt_{self.frames:012d}.pt"
            tmp = path.with_suffix(".pt.tmp")
            with open(tmp, "wb") as f:
                torch.save(payload, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
            for old in self.checkpoints(k)[:-KEEP_CHECKPOINTS]:
                old.unlink()
            self.write_episodes(k)
        if agents is None:
            self._last_checkpoint = self.frames

    def close_batch(self, components: dict[str, Any], reached: list[int]) -> bool:
        """After a batch's updates: the agents in `reached` stop at the criterion (their
        last checkpoint and summary); a checkpoint of all when one is due or the run
        stops. True when the training loop ends (stop signal, or every agent done)."""
        if reached:
            self.save_checkpoint(components, agents=reached)
            self.finish(reached, reason="criterion")
        if self.checkpoint_due() or self.stop_requested or self.done:
            self.save_checkpoint(components)
        return self.stop_requested or self.done

    def resume(self, components: dict[str, Any]) -> None:
        """Load the newest frame count every seed has a readable checkpoint of (a corrupt
        one is skipped with a warning) into `components` and the runs' counters;
        UnsafeCheckpointError at one that holds more than tensors and plain data,
        CorruptCheckpointError when none is left to go on from."""
        corrupt: list[CorruptCheckpointError] = []
        for frames in self._common_frames():
            payloads = []
            for k in range(self.num_agents):
                path = self.seed_dirs[k] / "checkpoints" / f"ckpt_{frames:012d}.pt"
                try:
                    payloads.append(load_checkpoint(path))
                except CorruptCheckpointError as error:  # truncated, say: try an older one
                    corrupt.append(error)
                    break
            else:
                break
        else:
            raise CorruptCheckpointError(
                f"{corrupt[0]}; no older checkpoint of every seed is readable to resume from"
            )
        for error in corrupt:
            warnings.warn(
                f"{error}: unreadable, resuming from the older checkpoint of {frames} steps",
                stacklevel=2,
            )
        for name, component in components.items():
            template = _template(component, payloads[0][name])
            component.load_state_dict(stack_agents([p[name] for p in payloads], template))
        self.frames = self._last_checkpoint = payloads[0]["frames"]
        self.wall_time_s = payloads[0]["wall_time_s"]
        for tracker, payload in zip(self.trackers, payloads, strict=True):
            tracker.load_state_dict(payload["tracker"])
        set_rng_state(payloads[0]["rng"])
        self._open()

    def checkpoint_due(self) -> bool:
        return self.frames - self._last_checkpoint >= self.cfg["checkpoint_interval"]

    # --- logging -------------------------------------------------------------------------
    def progress(self) -> tqdm:
        if self._progress is None:
            self._progress = tqdm(
                total=self.cfg["total_frames"],
                initial=self.frames,
                unit="step",
                desc=f"{self.algorithm} {self.cfg['task']} {self.cfg['controller']}",
                disable=not self.cfg["progress"],
                dynamic_ncols=True,
            )
        return self._progress

    def record_batch(self, batch: TensorDictBase, fps: float) -> list[int]:
        """Track the finished episodes of each active agent's rows of `batch` (agent-major,
        [K n, T]), advance the frame count, log, update the bar. Returns the agents that
        reached the criterion in this batch when `stop_at_criterion` is set."""
        reached = []
        steps = batch.numel() // self.num_agents
        if batch["next", "done"].any():
            per_agent = batch.reshape(self.num_agents, -1, *batch.shape[1:])
            for k in self.active:
                tracker = self.trackers[k]
                finished = tracker.update(per_agent[k], self.frames)
                if finished:  # log once per batch that ends episodes
                    scalars = {
                        "fps": fps,
                        "unstable_episodes": tracker.unstable,
                        "episode_score": float(np.mean([s for _, s, _ in finished])),
                        "episode_reward": float(np.mean([r for _, _, r in finished])),
                    }
                    if tracker.rolling is not None:
                        scalars["rolling_score"] = tracker.rolling
                    self.log(scalars, k, step=self.frames + steps)
                if self.cfg["stop_at_criterion"] and tracker.reached_all:
                    reached.append(k)
        self.frames += steps
        bar = self.progress()
        bar.n = self.frames
        if not bar.disable and time.monotonic() - self._postfix_time >= POSTFIX_INTERVAL_S:
            self._postfix_time = time.monotonic()
            scores = " ".join(
                f"{seed}:{'-' if t.rolling is None else f'{t.rolling:.2f}'}{'*' if f else ''}"
                for seed, t, f in zip(self.seeds, self.trackers, self.finished, strict=True)
            )
            bar.set_postfix_str(f"fps={fps * self.num_agents:.0f} score {scores}")
        return reached

    def log(self, scalars: dict[str, float], k: int | None = None, step: int | None = None):
        """Log `scalars` for agent k (per-agent values [K] when k is None: each agent its own)."""
        for j in self.active if k is None else [k]:
            logger = self.loggers[j]
            if logger is None:
                continue
            for name, value in scalars.items():
                value = value[j] if k is None and np.ndim(value) else value
                logger.log_scalar(name, float(value), step=self.frames if step is None else step)

    def write_episodes(self, k: int) -> None:
        tracker, seed_dir = self.trackers[k], self.seed_dirs[k]
        tmp = seed_dir / "episodes.csv.tmp"
        with open(tmp, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["end_step", "score", "return"])
            writer.writerows(zip(tracker.end_steps, tracker.scores, tracker.returns, strict=True))
        os.replace(tmp, seed_dir / "episodes.csv")

    def finish(self, agents: list[int] | None = None, reason: str | None = None) -> list[dict]:
        """Write episodes.csv and summary.json of `agents` (default: every active one) and
        stop their bookkeeping; return the summaries. `reason` is why they stop:
        "criterion", "budget", "interrupted", or "regroup" (incomplete: the process exits
        after an agent stopped at the criterion, `exit_on_agent_stop`, so that the sweep
        resumes the others as a smaller process). Default: budget if spent, else regroup
        or interrupted.

        With `exit_on_agent_stop`, agents stopping at the criterion while others train on
        set `stop_requested`: the loop then checkpoints the others and ends."""
        agents = self.active if agents is None else agents
        self.wall_time_s += time.monotonic() - self._start
        self._start = time.monotonic()
        summaries = []
        for k in agents:
            tracker = self.trackers[k]
            why = reason or (
                "budget"
                if self.frames >= self.cfg["total_frames"]
                else "regroup"
                if self.regrouping
                else "interrupted"
            )
            summary = {
                "task": self.cfg["task"],
                "controller": self.cfg["controller"],
                "algorithm": self.algorithm,
                "seed": self.seeds[k],
                "frames": self.frames,
                "total_frames": self.cfg["total_frames"],
                "complete": why in ("criterion", "budget"),
                "stop_reason": why,
                "steps_to_criterion": tracker.steps_to_criterion,
                "final_rolling_metric": tracker.rolling,
                "window": tracker.window,
                "criterion": tracker.criterion,
                "steps_to_criterion_by_window": tracker.steps_by_window(),
                "episodes": len(tracker.scores),
                "unstable_episodes": tracker.unstable,
                "wall_time_s": round(self.wall_time_s, 2),
                "agents_in_process": self.num_agents,
                "code": self.code,
                "cpu": self.cpu,
                "portable": self.portable,
            }
            self.write_episodes(k)
            tmp = self.seed_dirs[k] / "summary.json.tmp"
            with open(tmp, "w") as f:
                json.dump(summary, f, indent=2)
            os.replace(tmp, self.seed_dirs[k] / "summary.json")
            self.finished[k] = True
            if self.loggers[k] is not None:
                self.loggers[k].close()  # a wandb run is finished: its files are complete
            self._locks[k].close()  # its bookkeeping is over: the seed is free
            self.summaries[k] = summary
            summaries.append(summary)
            tqdm.write(
                f"seed {self.seeds[k]}: {why} at {self.frames} steps, steps to criterion "
                f"{summary['steps_to_criterion']}, rolling score {summary['final_rolling_metric']}"
            )
        if reason == "criterion" and self.active and self.cfg.get("exit_on_agent_stop"):
            self.regrouping = self.stop_requested = True
            tqdm.write(f"exiting to go on with seeds {[self.seeds[k] for k in self.active]} alone")
        if not self.active and self._progress is not None:
            self._progress.close()
            print(f"logs, checkpoints and summary.json in {self.dir}/seed*")
        return summaries
