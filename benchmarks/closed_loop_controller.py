"""Our controller transform against TorchRL's ClosedLoopMultiAction + LowLevelController.

    python benchmarks/closed_loop_controller.py [--repeats 7] [--envs 1,8]

Both run the impedance law on hammering: ours is `make_env("hammer", "impedance")` (9
substeps on the base env's raw arrays, the 10th through TorchRL's `step`); theirs wraps
the same base env in `ClosedLoopMultiAction.from_env(base, LowLevelController(law),
steps=10)`, so each of the 10 inner steps is a TorchRL `step` of the base env from
Python and a call of the law on a TensorDict of the observed q, qdot (float32). The law
takes its setpoint from the decision and the state at the first inner step of each
decision, as ours does. Prints the median time per policy step over repeated 29-step
episodes, timed alternately in one process, the ratio, and how far the two trajectories
end apart.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, Composite
from torchrl.envs import EnvBase
from torchrl.envs.transforms import ClosedLoopMultiAction
from torchrl.modules import LowLevelController

from torchrl_actionspaces import make_env
from torchrl_actionspaces.envs.hammer import HammerEnv
from torchrl_actionspaces.transforms import ImpedanceController

SUBSTEPS = 10
ACTION = (0.3, -0.2, 0.1, 0.05, -0.05, 0.1)


class ImpedanceLaw(TensorDictModuleBase):
    """("q", "qdot", "command") -> "action", the joint torque (N m) of our impedance law;
    the setpoint is taken at the first of every SUBSTEPS calls (one decision)."""

    def __init__(self, base: HammerEnv) -> None:
        super().__init__()
        self.in_keys, self.out_keys = ["q", "qdot", "command"], ["action"]
        self.ctrl = ImpedanceController()
        self.ctrl.configure_for_task(base)
        timestep_s = base.model.opt.timestep
        self.ctrl.bind(
            base.tool, gravity=base.gravity, num_envs=base.num_envs, timestep_s=timestep_s
        )
        self.calls = 0
        self.setpoint = None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        q = tensordict["q"].double().numpy()
        qdot = tensordict["qdot"].double().numpy()
        if self.calls % SUBSTEPS == 0:
            command = tensordict["command"].double().numpy()
            self.setpoint = self.ctrl.setpoint_from(command, q, qdot)
        self.calls += 1
        torque = self.ctrl.torque(self.setpoint, q, qdot)
        return tensordict.set("action", torch.as_tensor(torque, dtype=torch.float32))


def closed_loop_env(num_envs: int) -> EnvBase:
    base = HammerEnv(num_envs, seed=0)
    decision = Composite(command=Bounded(-1.0, 1.0, shape=(6,)))
    controller = LowLevelController(ImpedanceLaw(base), decision)
    return ClosedLoopMultiAction.from_env(base, controller, steps=SUBSTEPS)


def episode(env: EnvBase, key: str, num_envs: int, steps: int = 29) -> tuple[float, torch.Tensor]:
    """Seconds per policy step over `steps` steps of a fresh episode, and the final q."""
    td = env.reset()
    action = torch.tensor([ACTION]).expand(num_envs, 6).clone()
    tic = time.perf_counter()
    for _ in range(steps):
        td = env.step(td.set(key, action))["next"]
    return (time.perf_counter() - tic) / steps, td["q"].clone()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--envs", default="1,8", help="comma-separated num_envs")
    args = parser.parse_args()
    torch.set_num_threads(1)
    for num_envs in map(int, args.envs.split(",")):
        envs = {
            "ours": (make_env("hammer", "impedance", num_envs=num_envs, seed=0), "action"),
            "closed loop": (closed_loop_env(num_envs), "command"),
        }
        for env, key in envs.values():  # warm-up: compiled kernels, first allocations
            episode(env, key, num_envs, 3)
        times: dict[str, list[float]] = {name: [] for name in envs}
        final = {}
        for _ in range(args.repeats):
            for name, (env, key) in envs.items():
                seconds, final[name] = episode(env, key, num_envs)
                times[name].append(seconds)
        ours, theirs = (statistics.median(times[name]) for name in envs)
        gap = (final["ours"] - final["closed loop"]).abs().max().item()
        print(
            f"num_envs={num_envs}: ms per policy step, ours {1e3 * ours:.2f}, closed loop "
            f"{1e3 * theirs:.2f}, ratio {theirs / ours:.1f} (median of {args.repeats}); "
            f"final q differ by {gap:.1e} rad"
        )


if __name__ == "__main__":
    main()
