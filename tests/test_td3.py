"""TD3 (`algorithms/td3.py`): one agent's losses and gradients against TorchRL's TD3Loss;
K agents independent; the delayed actor and target updates; the compiled update against
the eager one; a checkpoint round trip that resumes bit for bit; the collector's actions."""

import copy
import io

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModule, set_interaction_type
from torch import nn
from torchrl.modules import ValueOperator
from torchrl.objectives import TD3Loss

from torchrl_actionspaces.algorithms.ensemble import AgentGenerators, agent_slice, stack_agents
from torchrl_actionspaces.algorithms.offpolicy import AgentReplayBuffer
from torchrl_actionspaces.algorithms.td3 import (
    CompiledTD3Update,
    TD3Agents,
    TD3AgentsPolicy,
    actor_description,
    make_td3_networks,
    td3_actor_loss,
    td3_critic_loss,
    td3_update,
)
from torchrl_actionspaces.training.runs import optimizer_template

OBS, ACT, BATCH, K = 11, 4, 100, 3
GAMMA, TAU, LR = 0.99, 0.005, 1e-3
TARGETS = ("target_policy", "target_q1", "target_q2")


def make_agents(num_agents: int, seed: int = 0) -> tuple[TD3Agents, list]:
    """Agents with targets moved away from the online networks (a trained-looking state)."""
    torch.manual_seed(seed)
    networks = [make_td3_networks(OBS, ACT) for _ in range(num_agents)]
    agents = TD3Agents(networks)
    with torch.no_grad():
        for name in TARGETS:
            for p in getattr(agents, name).parameters():
                p.add_(0.05 * torch.randn_like(p))
    return agents, networks


def make_batch(num_agents: int, seed: int = 1) -> tuple[dict, torch.Tensor]:
    """A replay-buffer batch [K, BATCH, ...] and its target-noise draw eps."""
    g = torch.Generator().manual_seed(seed)
    batch = {
        "observation": torch.randn(num_agents, BATCH, OBS, generator=g),
        "action": torch.rand(num_agents, BATCH, ACT, generator=g) * 2 - 1,
        "reward": torch.randn(num_agents, BATCH, generator=g),
        "terminated": (torch.rand(num_agents, BATCH, generator=g) < 0.1).float(),
        "next_observation": torch.randn(num_agents, BATCH, OBS, generator=g),
    }
    return batch, torch.randn(num_agents, BATCH, ACT, generator=g)


def load_agent(mlp: nn.Module, stacked: nn.Module, k: int = 0) -> nn.Module:
    """`mlp` (a plain MLP) with agent k's weights of the StackedMLP `stacked`."""
    linears = [m for m in mlp.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for linear, layer in zip(linears, stacked.layers, strict=True):
            linear.weight.copy_(layer.weight[k])
            linear.bias.copy_(layer.bias[k, 0])
    return mlp


def torchrl_td3(agents: TD3Agents, networks: list) -> TD3Loss:
    """TorchRL's TD3Loss (loss_function "l2", actions bounded to [-1, 1]) on plain MLPs
    carrying agent 0's weights, its target parameters set to agent 0's targets."""
    policy, q1, q2 = (copy.deepcopy(net) for net in networks[0])
    for mlp, name in ((policy, "policy"), (q1, "q1"), (q2, "q2")):
        load_agent(mlp, getattr(agents, name))
    actor = TensorDictModule(
        nn.Sequential(policy, nn.Tanh()), in_keys=["observation"], out_keys=["action"]
    )
    qvalues = [ValueOperator(q, in_keys=["observation", "action"]) for q in (q1, q2)]
    loss = TD3Loss(actor, qvalues, bounds=(-1.0, 1.0), loss_function="l2")
    loss.make_value_estimator(gamma=GAMMA)
    with torch.no_grad():
        theirs = loss.target_actor_network_params.flatten_keys(".").values()
        for mine, their in zip(agents.target_policy.parameters(), theirs, strict=True):
            their.copy_(mine[0].reshape(their.shape))
        theirs = list(loss.target_qvalue_network_params.flatten_keys(".").values())
        for i, net in enumerate((agents.target_q1, agents.target_q2)):
            for mine, their in zip(net.parameters(), theirs, strict=True):
                their[i].copy_(mine[0].reshape(their.shape[1:]))
    return loss


def torchrl_batch(batch: dict, k: int = 0) -> TensorDict:
    terminated = batch["terminated"][k].bool().unsqueeze(-1)
    return TensorDict(
        {
            "observation": batch["observation"][k],
            "action": batch["action"][k],
            "next": {
                "observation": batch["next_observation"][k],
                "reward": batch["reward"][k].unsqueeze(-1),
                "done": terminated,
                "terminated": terminated,
            },
        },
        batch_size=[BATCH],
    )


def stacked_grads(agents: TD3Agents, names: tuple[str, ...]) -> list[torch.Tensor]:
    """Agent 0's gradient of every parameter of the networks `names`, shaped as a plain
    Linear's (weight [out, in], bias [out])."""
    grads = []
    for name in names:
        for layer in getattr(agents, name).layers:
            grads += [layer.weight.grad[0], layer.bias.grad[0, 0]]
    return grads


# The two differ by float32 rounding only (TorchRL vmaps nn.Linear over the two Q
# networks, we run batched matrix products): measured 2e-7 relative on the losses, 3e-7
# of a gradient's largest entry on any gradient. Any different term (the
# noise's clip, the target action's clamp, a 0.5 factor, min vs Q_1, 1 - terminated,
# the target networks) moves them by far more.
LOSS_TOL = {"rtol": 1e-5, "atol": 1e-6}
GRAD_TOL = {"rtol": 1e-4, "atol": 1e-6}


def test_losses_and_gradients_equal_torchrl_td3loss():
    """On one agent and one batch, L_Q and its gradient in every Q parameter, and L_pi and
    its gradient in every actor parameter, equal TorchRL's TD3Loss (value_loss,
    actor_loss) on networks with the same weights and targets. The target-policy noise
    is the same draw: TorchRL draws it with torch.randn_like(action) from the global
    generator at the start of value_loss; seeding the global generator before that call
    and before our own randn_like of the same shape gives both the same eps, which
    enters both as (eps * 0.2).clamp(-0.5, 0.5)."""
    agents, networks = make_agents(1)
    batch, _ = make_batch(1)
    loss = torchrl_td3(agents, networks)
    td = torchrl_batch(batch)
    torch.manual_seed(123)
    noise = torch.randn_like(td["action"])
    torch.manual_seed(123)
    their_q, _ = loss.value_loss(td)
    their_q.backward()
    their_actor, _ = loss.actor_loss(td)
    their_actor.backward()

    ours = td3_critic_loss(agents, batch, noise[None], gamma=GAMMA)
    ours["loss_qvalue"].sum().backward()
    actor = td3_actor_loss(agents, batch)
    torch.testing.assert_close(ours["loss_qvalue"][0], their_q.detach(), **LOSS_TOL)
    torch.testing.assert_close(actor["loss_actor"][0], their_actor.detach(), **LOSS_TOL)
    assert all(p.grad is None for p in agents.policy.parameters())  # L_Q: critics only
    their_grads = [p.grad for p in loss.qvalue_network_params.flatten_keys(".").values()]
    mine = stacked_grads(agents, ("q1", "q2"))
    theirs = [g[i] for i in range(2) for g in their_grads]  # Q1's parameters, then Q2's
    for grad, their in zip(mine, theirs, strict=True):
        torch.testing.assert_close(grad, their, **GRAD_TOL)
        assert their.abs().max() > 0

    agents.zero_grad(set_to_none=True)
    actor["loss_actor"].sum().backward()
    assert all(p.grad is None for p in [*agents.q1.parameters(), *agents.q2.parameters()])
    their_grads = [p.grad for p in loss.actor_network_params.flatten_keys(".").values()]
    for grad, their in zip(stacked_grads(agents, ("policy",)), their_grads, strict=True):
        torch.testing.assert_close(grad, their, **GRAD_TOL)
        assert their.abs().max() > 0
    # the draw matters: another one moves L_Q
    other = td3_critic_loss(agents, batch, torch.randn(1, BATCH, ACT), gamma=GAMMA)
    assert not torch.allclose(other["loss_qvalue"], ours["loss_qvalue"], **LOSS_TOL)


def losses_and_grads(agents: TD3Agents, batch: dict, noise: torch.Tensor):
    agents.zero_grad(set_to_none=True)
    out = td3_critic_loss(agents, batch, noise, gamma=GAMMA) | td3_actor_loss(agents, batch)
    (out["loss_qvalue"] + out["loss_actor"]).sum().backward()
    grads = {n: p.grad for n, p in agents.named_parameters() if p.requires_grad}
    return out, grads


def test_agents_are_independent():
    """Agent k's losses among K = 3 agents equal those of agent k alone (a stack of one
    with its weights and targets, on its own batch) bit for bit, its gradients within
    float rounding (the backward's sums over the batch are blocked differently for a
    stack of 3 and of 1: measured 2e-7 relative at most); and changing the other agents'
    weights and data leaves agent 0's losses and gradients bit for bit as they were."""
    agents, networks = make_agents(K)
    batch, noise = make_batch(K)
    out, grads = losses_and_grads(agents, batch, noise)
    state = agents.state_dict()
    for k in range(K):
        single = TD3Agents([networks[k]])
        single.load_state_dict(stack_agents([agent_slice(state, k)], single.state_dict()))
        rows = {key: value[k : k + 1] for key, value in batch.items()}
        out_k, grads_k = losses_and_grads(single, rows, noise[k : k + 1])
        for key, value in out_k.items():
            assert torch.equal(out[key][k], value[0]), key
        for name, grad in grads_k.items():
            torch.testing.assert_close(grads[name][k], grad[0], rtol=1e-5, atol=1e-8, msg=name)

    other = copy.deepcopy(agents)
    with torch.no_grad():
        for p in other.parameters():
            p[1:].add_(0.3 * torch.randn_like(p[1:]))
    changed, changed_noise = make_batch(K, seed=5)
    for key, value in batch.items():
        changed[key][0] = value[0]
    changed_noise[0] = noise[0]
    out_b, grads_b = losses_and_grads(other, changed, changed_noise)
    for key, value in out.items():
        assert torch.equal(value[0], out_b[key][0]) and not torch.equal(value[1], out_b[key][1])
    for name, grad in grads.items():
        assert torch.equal(grad[0], grads_b[name][0]), name


def snapshot(agents: TD3Agents) -> dict[str, torch.Tensor]:
    return {name: p.detach().clone() for name, p in agents.named_parameters()}


def moved(before: dict, after: dict, prefix: str) -> bool:
    names = [n for n in before if n.startswith(f"{prefix}.")]
    return all(not torch.equal(before[n], after[n]) for n in names)


def unmoved(before: dict, after: dict, prefix: str) -> bool:
    return all(torch.equal(before[n], after[n]) for n in before if n.startswith(f"{prefix}."))


@pytest.mark.parametrize("policy_delay", [2, 3])
def test_actor_and_targets_move_every_policy_delay_updates(policy_delay):
    """The critics move at every update; the actor and the three targets only at the
    updates n = policy_delay, 2 policy_delay, ... (n counted from 1), and then all of
    them; the actor's Adam counts only its own steps."""
    agents, _ = make_agents(2)
    optim = torch.optim.Adam(agents.parameters(), lr=LR, fused=True)
    for n in range(1, 3 * policy_delay + 1):
        batch, noise = make_batch(2, seed=n)
        before = snapshot(agents)
        losses = td3_update(
            agents, optim, batch, noise, gamma=GAMMA, tau=TAU, policy_delay=policy_delay
        )
        after = snapshot(agents)
        delayed = n % policy_delay == 0
        assert moved(before, after, "q1") and moved(before, after, "q2")
        for name in ("policy", *TARGETS):
            assert (moved if delayed else unmoved)(before, after, name), (n, name)
        assert ("loss_actor" in losses) == delayed
    assert int(agents.updates) == 3 * policy_delay
    steps = {float(s["step"]) for s in optim.state_dict()["state"].values()}
    assert steps == {3.0 * policy_delay, 3.0}  # the critics' and the actor's


# The compiled and eager steps do the same float32 arithmetic in another order (inductor
# fuses and reorders): measured 3e-8 on any parameter after these updates, 5e-7 on the
# losses.
# A real difference (a term, Adam's bias correction for the actor's own step count, the
# actor seeing the critic before its step, the Polyak step) moves parameters by up to
# LR = 1e-3 per update.
COMPILED_TOL = {"rtol": 1e-4, "atol": 1e-5}


def test_compiled_update_follows_the_eager_update():
    """From the same agents and Adam, 6 updates with policy_delay 2 (three critic steps,
    three delayed ones, so both graphs): each agent's losses at every update, and its
    parameters, targets and Adam state after the last, agree within float32 rounding;
    the module and the optimiser's state_dict hold the compiled values."""
    agents, _ = make_agents(2)
    start = snapshot(agents)
    twin = copy.deepcopy(agents)
    optim = torch.optim.Adam(agents.parameters(), lr=LR, fused=True)
    twin_optim = torch.optim.Adam(twin.parameters(), lr=LR, fused=True)
    compiled = CompiledTD3Update(twin, twin_optim, gamma=GAMMA, tau=TAU, policy_delay=2)
    for n in range(1, 7):
        batch, noise = make_batch(2, seed=n)
        eager = td3_update(agents, optim, batch, noise, gamma=GAMMA, tau=TAU, policy_delay=2)
        losses = compiled(batch, noise)
        assert losses.keys() == eager.keys()
        for key, value in eager.items():
            torch.testing.assert_close(losses[key], value, **COMPILED_TOL, msg=key)
    assert compiled.compiled and int(twin.updates) == 6
    for (name, p), q in zip(agents.named_parameters(), twin.parameters(), strict=True):
        torch.testing.assert_close(q, p, **COMPILED_TOL, msg=name)
    state, twin_state = optim.state_dict()["state"], twin_optim.state_dict()["state"]
    assert state.keys() == twin_state.keys()
    for i in state:
        assert float(twin_state[i]["step"]) == float(state[i]["step"])
        for key in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(twin_state[i][key], state[i][key], **COMPILED_TOL)
    after = snapshot(agents)
    assert max(float((after[n] - start[n]).abs().max()) for n in start) > 100 * 1e-5


def run_steps(components: dict, steps: int, data: torch.Generator) -> list[dict]:
    """`steps` recipe-like iterations: one transition per agent into the buffer, then one
    update on a batch sampled by the agents' generators, with their noise."""
    agents, optim, generators, buffer = (
        components[key] for key in ("agents", "optim", "generators", "buffer")
    )
    out = []
    for _ in range(steps):
        transition = {
            "observation": torch.randn(agents.num_agents, OBS, generator=data),
            "action": torch.rand(agents.num_agents, ACT, generator=data) * 2 - 1,
            "reward": torch.randn(agents.num_agents, generator=data),
            "terminated": torch.zeros(agents.num_agents),
            "next_observation": torch.randn(agents.num_agents, OBS, generator=data),
        }
        buffer.extend(transition, torch.ones(agents.num_agents, dtype=torch.bool))
        sample = buffer.sample(16, generators)
        noise = generators.normal((16, ACT))
        out.append(td3_update(agents, optim, sample, noise, gamma=GAMMA, tau=TAU))
    return out


def make_components(seed: int) -> dict:
    agents, _ = make_agents(2, seed=seed)
    generators = AgentGenerators(2)
    for k, g in enumerate(generators.generators):
        g.manual_seed(seed + k)
    return {
        "agents": agents,
        "optim": torch.optim.Adam(agents.parameters(), lr=LR, fused=True),
        "generators": generators,
        "buffer": AgentReplayBuffer(2, capacity=64),
    }


def state_dicts(components: dict) -> dict:
    return {name: component.state_dict() for name, component in components.items()}


def test_checkpoint_round_trip_resumes_bit_for_bit():
    """The recipe's components (agents, optim, generators, buffer) saved per agent after 5
    updates (`runs.save_checkpoint`'s agent slices through torch.save) and loaded into
    fresh ones: the next 5 updates (delayed and not: the delay phase is in agents'
    `updates`) equal the uninterrupted run's, bit for bit."""
    components = make_components(seed=0)
    data = torch.Generator().manual_seed(9)
    run_steps(components, 5, data)
    states = state_dicts(components)
    files = []
    for k in range(2):
        file = io.BytesIO()
        torch.save({name: agent_slice(state, k) for name, state in states.items()}, file)
        files.append(file)
    data_state = data.get_state()
    expected = run_steps(components, 5, data)

    resumed = make_components(seed=7)  # other weights and generators, overwritten
    payloads = []
    for file in files:
        file.seek(0)
        payloads.append(torch.load(file, weights_only=True))
    for name, component in resumed.items():  # as runs.AgentRuns.resume
        saved = payloads[0][name]
        template = optimizer_template(component, saved) if name == "optim" else None
        template = template or component.state_dict()
        component.load_state_dict(stack_agents([p[name] for p in payloads], template))
    data.set_state(data_state)
    got = run_steps(resumed, 5, data)
    for mine, theirs in zip(got, expected, strict=True):
        assert mine.keys() == theirs.keys()
        assert all(torch.equal(mine[key], theirs[key]) for key in mine)
    for key, value in resumed["agents"].state_dict().items():
        assert torch.equal(value, components["agents"].state_dict()[key]), key


def test_collector_policy_actions():
    """The env gets mid + half a for the normalised a: tanh(pi(s)) outside exploration;
    under it clip(tanh(pi(s)) + 0.1 eps, -1, 1) with eps the agent's own generator's
    next draws; uniform in [-1, 1] during warm-up. The exported actor's description."""
    agents, _ = make_agents(K)
    with torch.no_grad():  # the first action near its bound, so that the clip acts
        agents.policy.layers[-1].bias[..., 0] = 3.0
    generators = AgentGenerators(K)
    for k, g in enumerate(generators.generators):
        g.manual_seed(k)
    mid, half = torch.tensor([0.0, 1.0, 0.0, -2.0]), torch.tensor([1.0, 0.5, 3.0, 2.0])
    policy = TD3AgentsPolicy(agents, generators, mid, half)
    obs = torch.randn(K * 200, OBS)
    td = TensorDict({"observation": obs}, [K * 200])
    mean = torch.tanh(agents.policy(obs.reshape(K, 200, OBS))).reshape(-1, ACT)
    with set_interaction_type(InteractionType.DETERMINISTIC):
        out = policy(td.clone())
    torch.testing.assert_close(out["action_unit"], mean)
    torch.testing.assert_close(out["action"], mid + half * out["action_unit"])
    states = [g.get_state() for g in generators.generators]
    with set_interaction_type(InteractionType.RANDOM):
        drawn = policy(td.clone())["action_unit"]
        policy.warmup = True
        warm = policy(td.clone())["action_unit"]
    eps = []
    for g, state in zip(generators.generators, states, strict=True):
        g.set_state(state)
        eps.append(torch.empty(200, ACT).normal_(generator=g))
    expected = (mean + 0.1 * torch.cat(eps)).clamp(-1, 1)
    torch.testing.assert_close(drawn, expected)
    assert (drawn.abs() == 1).any()  # the clip is reached
    assert warm.min() < -0.95 and warm.max() > 0.95 and warm.abs().max() <= 1
    assert actor_description(agents) == {
        "module": "policy",
        "layer_sizes": [OBS, 64, 64, ACT],
        "activation": "relu",
        "distribution": "deterministic_tanh",
        "exploration_noise": 0.1,
    }
