"""PPO as in the paper (stable-baselines PPO2 on TorchRL's ClipPPOLoss).

Separate policy and value networks, two hidden layers of 64 with tanh, orthogonal
initialisation (gain sqrt 2; 0.01 for the policy head, 1 for the value head). The policy
is a Gaussian with a state-independent log-std initialised at 0 (std 1 in policy
units); its samples are clipped to the action bound by the controller, and the
unclipped sample is what the log-probability is evaluated at. The loss is

    L = -min(r A, clip(r, 1 - eps, 1 + eps) A) + vf_coef * 0.5 max((V - R)^2, (V_clip - R)^2)
        - ent_coef * H(pi)

with minibatch-normalised advantages A and the value clipped to eps around its old
value (PPO2's cliprange_vf defaulting to cliprange).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import (
    AddStateIndependentNormalScale,
    InteractionType,
    TensorDictModule,
    TensorDictModuleBase,
)
from tensordict.nn.probabilistic import interaction_type
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss


def _orthogonal(mlp: nn.Module, last_gain: float) -> nn.Module:
    layers = [m for m in mlp.modules() if isinstance(m, nn.Linear)]
    for layer in layers:
        nn.init.orthogonal_(layer.weight, gain=math.sqrt(2))
        nn.init.zeros_(layer.bias)
    nn.init.orthogonal_(layers[-1].weight, gain=last_gain)
    return mlp


def make_ppo_actor_critic(
    observation_size: int, action_spec: TensorSpec, hidden: int = 64
) -> tuple[ProbabilisticActor, ValueOperator]:
    """Gaussian policy (state-independent std) and value network on "observation"."""
    action_dim = action_spec.shape[-1]
    policy_mlp = _orthogonal(
        MLP(
            in_features=observation_size,
            out_features=action_dim,
            num_cells=[hidden, hidden],
            activation_class=nn.Tanh,
        ),
        last_gain=0.01,
    )
    policy = TensorDictModule(
        nn.Sequential(policy_mlp, AddStateIndependentNormalScale(action_dim, init_value=0.0)),
        in_keys=["observation"],
        out_keys=["loc", "scale"],
    )
    actor = ProbabilisticActor(
        policy,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=IndependentNormal,
        return_log_prob=True,
    )
    value_mlp = _orthogonal(
        MLP(
            in_features=observation_size,
            out_features=1,
            num_cells=[hidden, hidden],
            activation_class=nn.Tanh,
        ),
        last_gain=1.0,
    )
    critic = ValueOperator(value_mlp, in_keys=["observation"])
    return actor, critic


class GaussianPolicy(TensorDictModuleBase):
    """The actor for the collector, "observation" -> "action", "action_log_prob", on plain
    tensors (no distribution objects): under random exploration a = loc + scale eps,
    eps ~ N(0, I) (the draw IndependentNormal makes), log pi(a) = sum(-eps^2 / 2 - log scale
    - log(2 pi) / 2); otherwise a = loc. It shares the actor's network and parameters."""

    def __init__(self, actor: ProbabilisticActor) -> None:
        super().__init__()
        self.in_keys, self.out_keys = ["observation"], ["action", "action_log_prob"]
        self.net = actor.module[0].module  # observation -> (loc, scale)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loc, scale = self.net(tensordict.get("observation"))
        if interaction_type() is InteractionType.RANDOM:
            noise = torch.empty_like(loc).normal_()
            action = loc + noise * scale
            log_prob = (-0.5 * noise**2 - scale.log() - _HALF_LOG_2PI).sum(-1)
        else:
            action, log_prob = loc, (-scale.log() - _HALF_LOG_2PI).sum(-1)
        return tensordict.set("action", action).set("action_log_prob", log_prob)


_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


class PaperPPOLoss(ClipPPOLoss):
    """ClipPPOLoss configured as stable-baselines PPO2 (the paper's PPO).

    Args:
        clip_epsilon: policy ratio clip, also the value clip (PPO2's cliprange_vf).
        ent_coef: entropy bonus coefficient. vf_coef: value loss coefficient, applied
            to 0.5 (V - R)^2 as in PPO2.
    """

    def __init__(
        self,
        actor: ProbabilisticActor,
        critic: ValueOperator,
        *,
        clip_epsilon: float = 0.2,
        ent_coef: float = 0.01,
        vf_coef: float = 0.5,
    ) -> None:
        super().__init__(
            actor,
            critic,
            clip_epsilon=clip_epsilon,
            entropy_bonus=ent_coef > 0,
            entropy_coeff=ent_coef,
            critic_coeff=0.5 * vf_coef,
            loss_critic_type="l2",
            normalize_advantage=True,
            clip_value=True,
        )

    @staticmethod
    def total(losses) -> torch.Tensor:
        """Sum of the loss terms of one forward pass."""
        return sum(v for k, v in losses.items() if k.startswith("loss_"))
