"""CrossQ (`algorithms/crossq.py`, `algorithms/batchrenorm.py`): the stacked batch
renormalisation against TorchRL's BatchRenorm1d; one agent's losses, gradients and
updated statistics against TorchRL's CrossQLoss; K agents independent; the delayed actor
and alpha updates; the compiled update against the eager one; a checkpoint round trip
that resumes bit for bit; the collector's actions."""

import copy
import io
import math

import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModule, set_interaction_type
from torch import nn
from torchrl.modules import BatchRenorm1d, ProbabilisticActor, ValueOperator
from torchrl.objectives import CrossQLoss

from torchrl_actionspaces.algorithms.batchrenorm import STATISTICS, StackedBatchRenorm
from torchrl_actionspaces.algorithms.crossq import (
    CompiledCrossQUpdate,
    CrossQAgents,
    CrossQAgentsPolicy,
    actor_description,
    crossq_agents_loss,
    crossq_update,
    make_crossq_networks,
    make_crossq_optimizer,
)
from torchrl_actionspaces.algorithms.ensemble import AgentGenerators, agent_slice, stack_agents
from torchrl_actionspaces.algorithms.offpolicy import AgentReplayBuffer
from torchrl_actionspaces.algorithms.sac import LOG_STD_MAX, LOG_STD_MIN, squashed_sample
from torchrl_actionspaces.training.runs import optimizer_template

OBS, ACT, BATCH, K = 11, 4, 256, 3
GAMMA, WARMUP = 0.99, 10
TERMS = ("loss_qvalue", "loss_actor", "loss_alpha")


def renorm_layers(module: nn.Module) -> list[BatchRenorm1d]:
    return [m for m in module.modules() if isinstance(m, BatchRenorm1d)]


def make_agents(num_agents: int, seed: int = 0, warmup_steps: int = WARMUP):
    """Agents whose critics' statistics are those of a critic past its warm-up (running
    statistics away from the batches', some of r and d at their clips) and log alpha
    away from 0."""
    torch.manual_seed(seed)
    networks = [
        make_crossq_networks(OBS, ACT, warmup_steps=warmup_steps) for _ in range(num_agents)
    ]
    with torch.no_grad():
        for network in networks:
            for layer in renorm_layers(network[1]) + renorm_layers(network[2]):
                layer.running_mean.copy_(0.5 * torch.randn_like(layer.running_mean))
                layer.running_var.copy_(torch.exp(2 * torch.randn_like(layer.running_var)))
                layer.num_batches_tracked.fill_(warmup_steps)
                layer.weight.add_(0.1 * torch.randn_like(layer.weight))
                layer.bias.add_(0.1 * torch.randn_like(layer.bias))
    agents = CrossQAgents(networks)
    with torch.no_grad():
        agents.log_alpha.copy_(torch.linspace(-0.7, 0.3, num_agents))
    return agents, networks


def make_batch(num_agents: int, seed: int = 1) -> tuple[dict, torch.Tensor]:
    """A replay-buffer batch [K, BATCH, ...] and its noise [K, 2, BATCH, A]."""
    g = torch.Generator().manual_seed(seed)
    batch = {
        "observation": torch.randn(num_agents, BATCH, OBS, generator=g),
        "action": torch.rand(num_agents, BATCH, ACT, generator=g) * 2 - 1,
        "reward": torch.randn(num_agents, BATCH, generator=g),
        "terminated": (torch.rand(num_agents, BATCH, generator=g) < 0.1).float(),
        "next_observation": torch.randn(num_agents, BATCH, OBS, generator=g),
    }
    return batch, torch.randn(num_agents, 2, BATCH, ACT, generator=g)


def test_batch_renorm_is_torchrls_batchrenorm1d_per_agent():
    """Two agents' StackedBatchRenorm equals two BatchRenorm1d on each agent's rows, in
    training (outputs, updated statistics, through the warm-up switch at 2 batches) and
    evaluation: bit for bit but for the batch variance's rounding (ours two-pass, theirs
    torch.var: measured 1e-6 on outputs of up to 12, the statistics equal; a different
    formula moves them by far more). At the fifth batch BatchRenorm1d's counter reaches 2
    warm-ups and its factor becomes 2 (its clamp of the counter is not in place); ours
    stays 1: it equals BatchRenorm1d with the counter held at one warm-up."""
    torch.manual_seed(0)
    theirs = [BatchRenorm1d(8, warmup_steps=2) for _ in range(2)]
    with torch.no_grad():
        for layer in theirs:
            layer.weight.add_(0.1 * torch.randn(8))
            layer.bias.add_(0.1 * torch.randn(8))
    ours = StackedBatchRenorm(2, 8, warmup_steps=2)
    with torch.no_grad():
        for name in ("weight", "bias", *STATISTICS):
            getattr(ours, name).copy_(torch.stack([getattr(layer, name) for layer in theirs]))
    for step in range(5):
        x = 2.0 * torch.randn(2, 64, 8) + torch.randn(2, 1, 8) * (step + 1)
        if step == 4:  # past 2 warm-ups: ours is renormalisation with factor 1
            for layer in theirs:
                layer.num_batches_tracked.fill_(2)
        y, statistics = ours.batch_forward(x)
        ours.load_state_dict(statistics, strict=False)
        for k, layer in enumerate(theirs):
            torch.testing.assert_close(y[k], layer(x[k]), rtol=1e-5, atol=1e-5)
            for name in STATISTICS[: 3 if step < 4 else 2]:  # the counters part at the 5th
                mine, theirs_ = getattr(ours, name)[k], getattr(layer, name)
                torch.testing.assert_close(mine, theirs_, rtol=1e-6, atol=1e-7, msg=name)
        for layer in theirs:
            layer.eval()
        x = torch.randn(2, 16, 8)
        for k, layer in enumerate(theirs):
            torch.testing.assert_close(ours(x)[k], layer(x[k]), rtol=1e-5, atol=1e-5)
        for layer in theirs:
            layer.train()
    assert int(ours.num_batches_tracked[0]) == 5


class SquashedGaussian(torch.distributions.Distribution):
    """sac.squashed_sample as a distribution for TorchRL's ProbabilisticActor: log sigma
    clipped to [-20, 2], the draw's noise from torch.randn_like on the global
    generator."""

    arg_constraints = {}
    has_rsample = True

    def __init__(self, loc: torch.Tensor, log_std: torch.Tensor) -> None:
        self.loc, self.log_std = loc, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        super().__init__(loc.shape[:-1], loc.shape[-1:], validate_args=False)

    def rsample_and_log_prob(self, sample_shape=()):
        return squashed_sample(self.loc, self.log_std, torch.randn_like(self.loc))

    def sample_and_log_prob(self, sample_shape=()):
        with torch.no_grad():
            return self.rsample_and_log_prob(sample_shape)


class Split(nn.Module):
    def forward(self, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return y.chunk(2, -1)


def torchrl_crossq(agents: CrossQAgents, networks: list) -> CrossQLoss:
    """TorchRL's CrossQLoss (loss_function "l2", target entropy -dim(A)) on copies of agent
    0's networks (agents were built from them: the same weights and statistics), its
    actor's distribution the project's squashed Gaussian, its log alpha agent 0's."""
    policy, q1, q2 = (copy.deepcopy(net) for net in networks[0])
    module = TensorDictModule(
        nn.Sequential(policy, Split()), in_keys=["observation"], out_keys=["loc", "log_std"]
    )
    actor = ProbabilisticActor(
        module,
        in_keys=["loc", "log_std"],
        distribution_class=SquashedGaussian,
        return_log_prob=False,
    )
    qvalues = [ValueOperator(q, in_keys=["observation", "action"]) for q in (q1, q2)]
    alpha = math.exp(float(agents.log_alpha[0].detach()))
    loss = CrossQLoss(
        actor, qvalues, loss_function="l2", target_entropy=-float(ACT), alpha_init=alpha
    )
    loss.make_value_estimator(gamma=GAMMA)
    with torch.no_grad():
        loss.log_alpha.copy_(agents.log_alpha[0])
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


def torchrl_key(name: str) -> str:
    """A StackedRenormMLP's parameter or buffer name as TorchRL's MLP names it: Linear i
    is module.(3 i), its BatchRenorm1d module.(3 i + 1)."""
    kind, i, leaf = name.split(".")
    return f"module.{3 * int(i) + (kind == 'norms')}.{leaf}"


# The two differ by float32 rounding only (TorchRL vmaps the two critics over nn.Linear
# and BatchRenorm1d, we run batched matrix products and reductions): measured equal
# losses and statistics, and gradients within 2e-6 of a gradient's largest entry. Any
# different term (the joint batch's statistics, the critics' mode in L_pi, old instead
# of updated statistics there, min vs Q_1, the 0.5 factor, alpha's detach) moves them by
# far more.
LOSS_TOL = {"rtol": 1e-5, "atol": 1e-6}
GRAD_TOL = {"rtol": 1e-4, "atol": 1e-6}


def test_losses_gradients_and_statistics_equal_torchrl_crossqloss():
    """On one agent and one batch, with the critics past their warm-up: L_Q, L_pi,
    L_alpha, alpha and the entropy, the gradient of their sum in every parameter (the
    critics' Linear and BatchRenorm weights, the actor's, log alpha) and the critics'
    updated statistics equal TorchRL's CrossQLoss (forward) on networks with the same
    weights and statistics. The noise is the same draws: TorchRL's actor samples a'
    (qvalue_loss) and then a~ (actor_loss) with the distribution's torch.randn_like on
    the global generator; seeding it before the loss's forward and before our two
    randn_like of the same shape gives both the same eps' and eps."""
    agents, networks = make_agents(1)
    batch, _ = make_batch(1)
    loss = torchrl_crossq(agents, networks)
    td = torchrl_batch(batch)
    torch.manual_seed(123)
    noise = torch.stack([torch.randn_like(td["action"]), torch.randn_like(td["action"])])
    torch.manual_seed(123)
    theirs = loss(td)
    sum(theirs[term] for term in TERMS).backward()

    before = {name: value.clone() for name, value in agents.named_buffers()}
    ours, statistics = crossq_agents_loss(agents, batch, noise[None], gamma=GAMMA)
    sum(ours[term] for term in TERMS).sum().backward()
    assert all(torch.equal(before[n], value) for n, value in agents.named_buffers())  # unwritten
    for key in (*TERMS, "alpha", "entropy"):
        torch.testing.assert_close(ours[key][0], theirs[key].detach(), **LOSS_TOL, msg=key)
    their_critics = loss.qvalue_network_params.flatten_keys(".")
    for i, name in enumerate(("q1", "q2")):
        for leaf, p in getattr(agents, name).named_parameters():
            their = their_critics[torchrl_key(leaf)].grad[i]
            torch.testing.assert_close(p.grad[0].reshape(their.shape), their, **GRAD_TOL)
            assert their.abs().max() > 0, leaf
        for leaf, _ in getattr(agents, name).named_buffers():
            their = their_critics[torchrl_key(leaf)][i]  # written by TorchRL's forward
            mine = statistics[f"{name}.{leaf}"][0]
            torch.testing.assert_close(mine, their, rtol=1e-6, atol=1e-7, msg=leaf)
    their_actor = loss.actor_network_params.flatten_keys(".").values()
    for p, their in zip(agents.policy.parameters(), their_actor, strict=True):
        torch.testing.assert_close(p.grad[0].reshape(their.shape), their.grad, **GRAD_TOL)
        assert their.grad.abs().max() > 0
    torch.testing.assert_close(agents.log_alpha.grad[0], loss.log_alpha.grad, **GRAD_TOL)

    # L_pi reads the statistics L_Q's pass updated (as TorchRL's): the old ones differ
    x = torch.cat([batch["observation"], torch.zeros(1, BATCH, ACT)], -1)
    updated = {name[3:]: value for name, value in statistics.items() if name[:3] == "q1."}
    assert not torch.allclose(agents.q1(x), agents.q1(x, updated), **LOSS_TOL)


def losses_and_grads(agents: CrossQAgents, batch: dict, noise: torch.Tensor):
    agents.zero_grad(set_to_none=True)
    out, statistics = crossq_agents_loss(agents, batch, noise, gamma=GAMMA)
    sum(out[term] for term in TERMS).sum().backward()
    grads = {n: p.grad for n, p in agents.named_parameters()}
    return out | statistics, grads


def test_agents_are_independent():
    """Agent k's losses, updated statistics and gradients among K = 3 agents equal those
    of agent k alone (a stack of one with its weights and statistics, on its own batch)
    within float rounding (sums over the batch are blocked differently for a stack of 3
    and of 1: measured one ulp on a loss, 2e-6 absolute on gradients up to 27, the
    tolerance of the TorchRL comparison); and changing the other agents' weights,
    statistics and data leaves agent 0's losses, statistics and gradients bit for bit as
    they were: each agent's batch statistics are of its own rows."""
    agents, networks = make_agents(K)
    batch, noise = make_batch(K)
    out, grads = losses_and_grads(agents, batch, noise)
    state = agents.state_dict()
    for k in range(K):
        single = CrossQAgents([networks[k]])
        single.load_state_dict(stack_agents([agent_slice(state, k)], single.state_dict()))
        rows = {key: value[k : k + 1] for key, value in batch.items()}
        out_k, grads_k = losses_and_grads(single, rows, noise[k : k + 1])
        for key, value in out_k.items():
            torch.testing.assert_close(out[key][k], value[0], rtol=1e-6, atol=0, msg=key)
        for name, grad in grads_k.items():
            torch.testing.assert_close(grads[name][k], grad[0], **GRAD_TOL, msg=name)

    other = copy.deepcopy(agents)
    with torch.no_grad():
        for p in [*other.parameters(), *other.buffers()]:
            if p.ndim and p.dtype.is_floating_point:
                p[1:].add_(0.3 * torch.rand_like(p[1:]))  # running_var stays positive
    changed, changed_noise = make_batch(K, seed=5)
    for key, value in batch.items():
        changed[key][0] = value[0]
    changed_noise[0] = noise[0]
    out_b, grads_b = losses_and_grads(other, changed, changed_noise)
    for key, value in out.items():
        assert torch.equal(value[0], out_b[key][0]), key
        if value.dtype.is_floating_point:
            assert not torch.equal(value[1], out_b[key][1]), key
    for name, grad in grads.items():
        assert torch.equal(grad[0], grads_b[name][0]), name


def snapshot(agents: CrossQAgents) -> dict[str, torch.Tensor]:
    return {name: value.detach().clone() for name, value in agents.state_dict().items()}


def test_actor_and_alpha_move_every_policy_delay_updates():
    """The critics and their statistics move at every update; the actor and log alpha
    only at the updates n = 3, 6, 9 (n counted from 1); the actor's and alpha's Adam
    count only their own steps."""
    agents, _ = make_agents(2)
    optim = make_crossq_optimizer(agents)
    for n in range(1, 10):
        batch, noise = make_batch(2, seed=n)
        before = snapshot(agents)
        losses = crossq_update(agents, optim, batch, noise, gamma=GAMMA, policy_delay=3)
        after = snapshot(agents)
        delayed = n % 3 == 0
        for name in before:
            if name.startswith(("q1.", "q2.")):
                assert not torch.equal(before[name], after[name]), (n, name)
            elif name.startswith("policy.") or name == "log_alpha":
                assert torch.equal(before[name], after[name]) != delayed, (n, name)
        assert ("loss_actor" in losses) == ("loss_alpha" in losses) == delayed
    assert int(agents.updates) == 9
    steps = {float(s["step"]) for s in optim.state_dict()["state"].values()}
    assert steps == {9.0, 3.0}  # the critics', and the actor's and alpha's


# The compiled and eager steps do the same float32 arithmetic in another order (inductor
# fuses and reorders): measured 7e-7 on any parameter or statistic after these updates,
# 5e-7 relative on the losses. A real difference (a term, a statistic written or read at another
# time, Adam's betas or its step counts per group) moves parameters by up to LR = 1e-3
# per update.
COMPILED_TOL = {"rtol": 1e-4, "atol": 1e-5}


def test_compiled_update_follows_the_eager_update():
    """From the same agents and Adam, 6 updates with policy_delay 3 (four critic steps, two
    delayed, so both graphs) and the renormalisation switched on after 2 updates: each
    agent's losses at every update, and its parameters, statistics and Adam state after
    the last, agree within float32 rounding; the module's and the optimiser's
    state_dicts hold the compiled values."""
    agents, _ = make_agents(2, warmup_steps=2)
    for norm in (*agents.q1.norms, *agents.q2.norms):
        norm.num_batches_tracked.zero_()
    start = snapshot(agents)
    twin = copy.deepcopy(agents)
    optim, twin_optim = make_crossq_optimizer(agents), make_crossq_optimizer(twin)
    compiled = CompiledCrossQUpdate(twin, twin_optim, gamma=GAMMA, policy_delay=3)
    for n in range(1, 7):
        batch, noise = make_batch(2, seed=n)
        eager = crossq_update(agents, optim, batch, noise, gamma=GAMMA, policy_delay=3)
        losses = compiled(batch, noise)
        assert losses.keys() == eager.keys()
        for key, value in eager.items():
            torch.testing.assert_close(losses[key], value, **COMPILED_TOL, msg=key)
    assert compiled.compiled
    mine, theirs = agents.state_dict(), twin.state_dict()
    for name, value in mine.items():
        torch.testing.assert_close(theirs[name], value, **COMPILED_TOL, msg=name)
    assert int(theirs["q1.norms.0.num_batches_tracked"][0]) == 6
    state, twin_state = optim.state_dict()["state"], twin_optim.state_dict()["state"]
    assert state.keys() == twin_state.keys()
    for i in state:
        assert float(twin_state[i]["step"]) == float(state[i]["step"])
        for key in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(twin_state[i][key], state[i][key], **COMPILED_TOL)
    assert max(float((mine[n] - start[n]).abs().max()) for n in start) > 100 * 1e-5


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
        noise = generators.normal((2, 16, ACT))
        out.append(crossq_update(agents, optim, sample, noise, gamma=GAMMA))
    return out


def make_components(seed: int) -> dict:
    agents, _ = make_agents(2, seed=seed, warmup_steps=7)  # switches on after the round trip
    for norm in (*agents.q1.norms, *agents.q2.norms):
        norm.num_batches_tracked.zero_()
    generators = AgentGenerators(2)
    for k, g in enumerate(generators.generators):
        g.manual_seed(seed + k)
    return {
        "agents": agents,
        "optim": make_crossq_optimizer(agents),
        "generators": generators,
        "buffer": AgentReplayBuffer(2, capacity=64),
    }


def test_checkpoint_round_trip_resumes_bit_for_bit():
    """The recipe's components (agents with the critics' statistics and the update count,
    optim, generators, buffer) saved per agent after 5 updates (`runs.save_checkpoint`'s
    agent slices through torch.save) and loaded into fresh ones: the next 5 updates
    (delayed and not, across the renormalisation's switch) equal the uninterrupted
    run's, bit for bit."""
    components = make_components(seed=0)
    data = torch.Generator().manual_seed(9)
    run_steps(components, 5, data)
    states = {name: component.state_dict() for name, component in components.items()}
    assert "q2.norms.1.running_var" in states["agents"]
    files = []
    for k in range(2):
        file = io.BytesIO()
        torch.save({name: agent_slice(state, k) for name, state in states.items()}, file)
        files.append(file)
    data_state = data.get_state()
    expected = run_steps(components, 5, data)

    resumed = make_components(seed=7)  # other weights, statistics and generators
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
    """The env gets mid + half a for the normalised a: tanh(mu) outside exploration, the
    squashed draw with the agent's own generator's next draws under it, uniform in
    [-1, 1] during warm-up. The exported actor's description."""
    agents, _ = make_agents(K)
    generators = AgentGenerators(K)
    for k, g in enumerate(generators.generators):
        g.manual_seed(k)
    mid, half = torch.tensor([0.0, 1.0, 0.0, -2.0]), torch.tensor([1.0, 0.5, 3.0, 2.0])
    policy = CrossQAgentsPolicy(agents, generators, mid, half)
    obs = torch.randn(K * 200, OBS)
    td = TensorDict({"observation": obs}, [K * 200])
    mu, log_std = agents.policy_params(obs.reshape(K, 200, OBS))
    with set_interaction_type(InteractionType.DETERMINISTIC):
        out = policy(td.clone())
    torch.testing.assert_close(out["action_unit"], torch.tanh(mu).reshape(-1, ACT))
    torch.testing.assert_close(out["action"], mid + half * out["action_unit"])
    states = [g.get_state() for g in generators.generators]
    with set_interaction_type(InteractionType.RANDOM):
        drawn = policy(td.clone())["action_unit"]
        policy.warmup = True
        warm = policy(td.clone())["action_unit"]
    for g, state in zip(generators.generators, states, strict=True):
        g.set_state(state)
    expected = squashed_sample(mu, log_std, generators.normal((200, ACT)))[0]
    torch.testing.assert_close(drawn, expected.reshape(-1, ACT))
    assert warm.min() < -0.95 and warm.max() > 0.95 and warm.abs().max() <= 1
    assert actor_description(agents) == {
        "module": "policy",
        "layer_sizes": [OBS, 64, 64, 2 * ACT],
        "activation": "relu",
        "distribution": "tanh_gaussian",
        "log_std_range": [LOG_STD_MIN, LOG_STD_MAX],
        "batch_renorm": False,
    }
