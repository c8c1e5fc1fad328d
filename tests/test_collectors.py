"""Collection in worker processes (`num_collectors=k`): both recipes train with two
workers, the workers act with the training process's current weights and SAC's warm-up
flag, and a worker that fails at start-up ends the run within seconds with its message."""

import pickle
import subprocess
import sys
import time

import pytest
import torch
from test_recipes import RECIPES, SCRIPTS, run

from torchrl_actionspaces.algorithms.ensemble import AgentGenerators
from torchrl_actionspaces.algorithms.sac import SACAgents, SACAgentsPolicy, make_sac_networks
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.training import make
from torchrl_actionspaces.training.config import load_config

WORKER_FAILURE = "this env cannot be built in a collector worker"


@pytest.mark.parametrize(
    ("name", "frames", "extra"),
    [("ppo", 4096, []), ("sac", 300, ["frames_per_batch=4", "utd_ratio=1"])],
)
def test_recipe_trains_with_two_workers(tmp_path, name, frames, extra):
    """A short run with num_collectors=2 reaches its budget and writes its summary."""
    summary = run(name, tmp_path, "num_collectors=2", f"total_frames={frames}", *extra)
    assert summary["complete"] and summary["stop_reason"] == "budget"
    assert summary["frames"] >= frames
    assert (tmp_path / "seed0" / "summary.json").exists()


def test_workers_follow_the_weights_and_the_warmup_flag():
    """The workers read the training process's weights and buffers in place: the warm-up
    flag and a changed actor reach actions collected afterwards."""
    cfg = load_config(
        RECIPES / "sac.yaml",
        ["num_collectors=2", "num_envs=2", "frames_per_batch=8"],
        algorithm="sac",
    )
    env = make.make_training_env(cfg, "sac")
    obs, act = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    agents = SACAgents([make_sac_networks(obs, act, cfg["hidden"])], alpha_init=1.0)
    policy = SACAgentsPolicy(agents, AgentGenerators(1), torch.zeros(act), torch.ones(act))
    last = agents.policy.layers[-1]

    def point_actor(sign: float) -> None:  # tanh(mu) = sign, log_std at its minimum
        with torch.no_grad():
            last.weight.zero_()
            last.bias[..., :act] = 10.0 * sign
            last.bias[..., act:] = -20.0

    point_actor(1.0)
    policy.warmup = True
    collector = make.make_collector(cfg, "sac", env, policy, total_frames=100_000)
    try:
        batches = iter(collector)
        assert next(batches)["action_unit"].min() < 0.9  # warm-up: uniform actions
        policy.warmup = False
        assert _reaches(batches, 1.0)
        point_actor(-1.0)
        assert _reaches(batches, -1.0)
    finally:
        collector.shutdown()


def _reaches(batches, action: float, tries: int = 40) -> bool:
    """Whether one of the next `tries` batches (those collected before a change may
    still be queued) has every normalised action at `action`."""
    target = torch.tensor(action)
    return any(
        torch.allclose(next(batches)["action_unit"], target, atol=1e-3) for _ in range(tries)
    )


def test_pickled_generators_draw_from_the_receivers_global_generator():
    """A pickled AgentGenerators holds no tensor and draws from the global generator, which
    each collector worker seeds with its own seed."""
    generators = AgentGenerators(1)
    generators[0].manual_seed(0)
    copy = pickle.loads(pickle.dumps(generators))
    draws = []
    for seed in (1, 1, 2):
        torch.manual_seed(seed)
        draws.append(copy.normal((3,)))
    assert torch.equal(draws[0], draws[1]) and not torch.equal(draws[0], draws[2])
    assert not torch.equal(draws[0], generators.normal((3,)))


def test_worker_options_refused_up_front(tmp_path):
    """Several seeds and observation normalisation cannot run in worker processes."""
    for algorithm, overrides in [
        ("ppo", ["num_collectors=2", "seeds=0,1"]),
        ("sac", ["num_collectors=2", "obs_norm=true"]),
    ]:
        with pytest.raises(InputError, match="num_collectors"):
            run(algorithm, tmp_path, *overrides, "total_frames=64")


# a PPO run whose env factory raises in the workers only, printing when
FAILING_RUN = f"""
import multiprocessing, runpy, sys, time
from torchrl_actionspaces.training import make

build_env = make.make_training_env

def failing_in_workers(cfg, algorithm, seeds=None):
    if multiprocessing.parent_process() is not None:
        print("worker fails at", time.monotonic(), file=sys.stderr, flush=True)
        raise RuntimeError({WORKER_FAILURE!r})
    return build_env(cfg, algorithm, seeds)

make.make_training_env = failing_in_workers
runpy.run_path({str(SCRIPTS / "ppo.py")!r}, run_name="__main__")
"""


def test_worker_failing_at_startup_ends_the_run_with_its_message(tmp_path):
    """A worker whose env cannot be built: the run exits (it used to hang at exit) within
    a minute of the failure (seconds on an idle machine), with the worker's error."""
    argv = ["num_collectors=2", "total_frames=4096", "progress=false", "logger.backend=none"]
    done = subprocess.run(
        [sys.executable, "-c", FAILING_RUN, *argv, f"output_dir={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    ended = time.monotonic()  # CLOCK_MONOTONIC: one clock for every process
    assert done.returncode == 1
    assert f"RuntimeError: {WORKER_FAILURE}" in done.stderr
    failed = float(done.stderr.split("worker fails at ")[1].split()[0])
    assert ended - failed < 60, f"the run ended {ended - failed:.0f} s after the failure"
