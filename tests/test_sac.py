"""SAC's loss (SPEC section 6): the fast tensor path computes what TorchRL's SACLoss does."""

from pathlib import Path

import pytest
import torch
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.modules import TanhNormal
from torchrl.objectives import SoftUpdate

from torchrl_actionspaces.algorithms.sac import (
    PaperSACLoss,
    PolyakUpdate,
    SquashedGaussianPolicy,
    make_sac_networks,
)
from torchrl_actionspaces.config import load_config
from torchrl_actionspaces.make import make_training_env

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def make_loss(env) -> PaperSACLoss:
    torch.manual_seed(0)
    actor, qvalue, value = make_sac_networks(
        env.observation_spec["observation"].shape[-1], env.action_spec, 64
    )
    return PaperSACLoss(actor, qvalue, value, gamma=0.99, alpha_init=0.5)


@pytest.fixture(scope="module")
def env():
    return make_training_env(load_config(RECIPES / "sac.yaml", []), "sac")


@pytest.fixture(scope="module")
def loss_and_batch(env):
    loss = make_loss(env)
    with torch.no_grad():  # a target V' and an entropy coefficient away from their inits
        loss.target_value_network_params.apply_(lambda t: t.add_(0.05 * torch.randn_like(t)))
        loss.log_alpha.fill_(-0.3)
    batch = env.rollout(64, break_when_any_done=False).reshape(-1).exclude("loc", "scale")
    batch["next", "terminated"] = batch["next", "done"].clone()
    batch["next", "terminated"][[3, 40]] = True
    batch["next", "reward"] = torch.randn_like(batch["next", "reward"])
    return loss, batch


def losses_and_grads(loss, forward, batch):
    torch.manual_seed(1)
    out = forward(batch.clone())
    loss.zero_grad()
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    return out, {name: p.grad.clone() for name, p in loss.named_parameters()}


def test_fast_loss_matches_torchrl_sacloss(loss_and_batch):
    """Same losses (the same random draws in the same order) and the same gradients as
    TorchRL's SACLoss.forward, to float32 rounding."""
    loss, batch = loss_and_batch
    reference, reference_grads = losses_and_grads(loss, loss.reference_forward, batch)
    fast, fast_grads = losses_and_grads(loss, loss, batch)
    assert set(fast.keys()) == set(reference.keys())
    for key in reference.keys():
        torch.testing.assert_close(fast[key], reference[key], rtol=1e-5, atol=1e-6)
    assert reference_grads.keys() == fast_grads.keys()
    for name, grad in reference_grads.items():
        torch.testing.assert_close(fast_grads[name], grad, rtol=1e-4, atol=1e-5, msg=name)
        assert grad.abs().max() > 0, name  # every parameter gets a gradient


def test_squashed_sample_matches_tanh_normal(loss_and_batch):
    loss, _ = loss_and_batch
    loc, scale = 3 * torch.randn(256, 6), 2 * torch.rand(256, 6) + 1e-3
    torch.manual_seed(2)
    low, high = loss._action_mid - loss._action_half, loss._action_mid + loss._action_half
    action, log_prob = TanhNormal(loc, scale, low=low, high=high).rsample_and_log_prob()
    torch.manual_seed(2)
    fast_action, fast_log_prob = loss._squashed_sample(loc, scale)
    torch.testing.assert_close(fast_action, action)
    torch.testing.assert_close(fast_log_prob, log_prob, rtol=1e-5, atol=1e-4)


def test_polyak_update_matches_soft_update(env):
    """PolyakUpdate moves the target V' exactly as TorchRL's SoftUpdate does."""
    loss = make_loss(env)
    soft, polyak = SoftUpdate(loss, tau=0.005), PolyakUpdate(loss, tau=0.005)
    with torch.no_grad():
        loss.value_network_params.apply_(lambda p: p.add_(torch.randn_like(p)))
    start = loss.target_value_network_params.clone()
    for _ in range(3):
        soft.step()
    expected = loss.target_value_network_params.clone()
    loss.target_value_network_params.update_(start)
    for _ in range(3):
        polyak.step()
    assert (loss.target_value_network_params != start).any()
    for key, value in expected.items(True, True):
        torch.testing.assert_close(loss.target_value_network_params.get(key), value, rtol=0, atol=0)


def test_collector_policy_acts_as_the_actor(env):
    """SquashedGaussianPolicy draws what the ProbabilisticActor draws (same seed), and
    outside random exploration gives the actor's deterministic action."""
    torch.manual_seed(0)
    actor, _, _ = make_sac_networks(
        env.observation_spec["observation"].shape[-1], env.action_spec, 64
    )
    policy = SquashedGaussianPolicy(actor)
    td = env.reset()
    for mode in (InteractionType.RANDOM, InteractionType.DETERMINISTIC):
        with set_interaction_type(mode):
            torch.manual_seed(3)
            expected = actor(td.clone())["action"]
            torch.manual_seed(3)
            action = policy(td.clone())["action"]
        torch.testing.assert_close(action, expected)
