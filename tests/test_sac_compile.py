"""The compiled SAC update (`CompiledSACUpdate`, sac.yaml's compile=true) against the eager
one (`sac_update`, compile=false). The case compiles once: about 20 s with inductor's
cache warm, 40-80 s cold on a loaded 2-core machine."""

import copy

import pytest
import torch

from torchrl_actionspaces.algorithms.sac import (
    CompiledSACUpdate,
    SACAgents,
    make_sac_networks,
    sac_update,
)

OBS, ACT, BATCH, UPDATES, LR = 11, 4, 64, 50, 3e-4
# The two paths do the same float32 arithmetic in another order (inductor fuses ops,
# reorders the batch reductions and the backward, and runs Adam as its own kernel), so
# they differ by rounding: at most 3e-7 on any parameter after 50 updates, as measured.
# A real difference (a loss term, a gradient path, Adam's bias correction, the Polyak
# step) moves parameters by up to LR = 3e-4 per update; 1e-5 lies well between.
TOL = {"rtol": 1e-4, "atol": 1e-5}


def batches(num_agents: int):
    """UPDATES replay-buffer batches [K, BATCH, ...] and their policy noise."""
    g = torch.Generator().manual_seed(1)
    for _ in range(UPDATES):
        batch = {
            "observation": torch.randn(num_agents, BATCH, OBS, generator=g),
            "action": torch.rand(num_agents, BATCH, ACT, generator=g) * 2 - 1,
            "reward": torch.randn(num_agents, BATCH, generator=g),
            "terminated": (torch.rand(num_agents, BATCH, generator=g) < 0.1).float(),
            "next_observation": torch.randn(num_agents, BATCH, OBS, generator=g),
        }
        yield batch, torch.randn(num_agents, BATCH, ACT, generator=g)


@pytest.mark.parametrize("num_agents", [3])  # stacked agents; one agent is a stack of one
def test_compiled_update_follows_the_eager_update(num_agents):
    """From the same agents and Adam, UPDATES updates on the same batches and noise: each
    agent's losses at every update, and its parameters, V' and Adam state after the last,
    agree within float32 rounding (TOL); the module and the optimiser's state_dict hold
    the compiled values (views into its buffers)."""
    torch.manual_seed(0)
    agents = SACAgents([make_sac_networks(OBS, ACT) for _ in range(num_agents)], alpha_init=1.0)
    start = {name: p.detach().clone() for name, p in agents.named_parameters()}
    twin = copy.deepcopy(agents)
    optim = torch.optim.Adam(agents.parameters(), lr=LR, fused=True)
    twin_optim = torch.optim.Adam(twin.parameters(), lr=LR, fused=True)
    compiled = CompiledSACUpdate(twin, twin_optim, gamma=0.99, tau=0.005)
    for batch, noise in batches(num_agents):
        eager = sac_update(agents, optim, batch, noise, gamma=0.99, tau=0.005)
        losses = compiled(batch, noise)
        for key, value in eager.items():
            for k in range(num_agents):
                torch.testing.assert_close(losses[key][k], value[k].detach(), **TOL, msg=key)
    moved = 0.0
    state, twin_state = optim.state_dict()["state"], twin_optim.state_dict()["state"]
    assert state.keys() == twin_state.keys()
    pairs = zip(agents.named_parameters(), twin.parameters(), strict=True)
    for i, ((name, p), q) in enumerate(pairs):
        for k in range(num_agents):
            torch.testing.assert_close(q[k], p[k].detach(), **TOL, msg=name)
        if i in state:
            assert float(twin_state[i]["step"]) == float(state[i]["step"]) == UPDATES
            for key in ("exp_avg", "exp_avg_sq"):
                torch.testing.assert_close(twin_state[i][key], state[i][key], **TOL, msg=name)
        moved = max(moved, float((p.detach() - start[name]).abs().max()))
    assert moved > 100 * TOL["atol"]  # the updates moved the parameters well past TOL
