"""SAC as in the paper: the first version (stable-baselines SAC) on TorchRL's SACLoss.

Separate networks with two hidden layers of 64 and ReLU: a tanh-squashed Gaussian
policy (state-dependent std) mapped onto the action bound, two Q networks Q(s, a) and a
state-value network V(s) with a Polyak-averaged target V' (no target Q networks):

    L_Q = (Q_i(s, a) - (r + gamma (1 - terminated) V'(s')))^2
    L_V = (V(s) - (min_i Q_i(s, a~) - alpha log pi(a~|s)))^2,   a~ ~ pi(.|s)
    L_pi = alpha log pi(a~|s) - min_i Q_i(s, a~)
    L_alpha = -log(alpha) (log pi(a~|s) + target_entropy),   target_entropy = -dim(A)
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import (
    InteractionType,
    NormalParamExtractor,
    TensorDictModule,
    TensorDictModuleBase,
)
from tensordict.nn.probabilistic import interaction_type
from torch import Tensor, nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


def make_sac_networks(
    observation_size: int, action_spec: TensorSpec, hidden: int = 64
) -> tuple[ProbabilisticActor, ValueOperator, ValueOperator]:
    """Squashed-Gaussian actor, Q(s, a) network and V(s) network on "observation"."""
    action_dim = action_spec.shape[-1]
    policy = TensorDictModule(
        nn.Sequential(
            MLP(
                in_features=observation_size,
                out_features=2 * action_dim,
                num_cells=[hidden, hidden],
                activation_class=nn.ReLU,
            ),
            NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
        ),
        in_keys=["observation"],
        out_keys=["loc", "scale"],
    )
    space = action_spec.space
    actor = ProbabilisticActor(
        policy,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": space.low[0], "high": space.high[0]},
        return_log_prob=False,
    )
    qvalue = ValueOperator(
        MLP(
            in_features=observation_size + action_dim,
            out_features=1,
            num_cells=[hidden, hidden],
            activation_class=nn.ReLU,
        ),
        in_keys=["observation", "action"],
    )
    value = ValueOperator(
        MLP(
            in_features=observation_size,
            out_features=1,
            num_cells=[hidden, hidden],
            activation_class=nn.ReLU,
        ),
        in_keys=["observation"],
    )
    return actor, qvalue, value


def squashed_normal_sample(
    loc: Tensor, scale: Tensor, mid: Tensor, half: Tensor
) -> tuple[Tensor, Tensor]:
    """A reparametrised draw of TanhNormal(loc, scale) on the bound mid +- half and its
    log-probability: what TorchRL's TanhNormal.rsample_and_log_prob computes (the same
    standard-normal draw), without building the distribution object."""
    noise = torch.empty_like(loc).normal_()
    preimage = loc + noise * scale
    limit = 1.0 - torch.finfo(loc.dtype).resolution  # TorchRL's safe tanh
    action = torch.tanh(preimage).clamp(-limit, limit) * half + mid
    # log N(preimage; loc, scale) - log |d action / d preimage|, with torch's
    # log(1 - tanh(x)^2) = 2 (log 2 - x - softplus(-2 x)); constants summed apart
    terms = 2.0 * (preimage + F.softplus(-2.0 * preimage)) - 0.5 * noise.square() - scale.log()
    constant = loc.shape[-1] * (_HALF_LOG_2PI + 2.0 * math.log(2.0)) + half.log().sum()
    return action, terms.sum(-1) - constant


class SquashedGaussianPolicy(TensorDictModuleBase):
    """The actor's policy for the collector, "observation" -> "action", on plain tensors
    (no distribution objects, no TensorDictModule dispatch): a draw of its TanhNormal
    under random exploration (the collector's; the same draw ProbabilisticActor makes),
    otherwise TanhNormal's deterministic sample (the squashed mean, the actor's default).
    It shares the actor's network and parameters."""

    def __init__(self, actor: ProbabilisticActor) -> None:
        super().__init__()
        self.in_keys, self.out_keys = ["observation"], ["action"]
        self.net = actor.module[0].module  # observation -> (loc, scale)
        bound = actor.module[1].distribution_kwargs
        self.register_buffer("action_mid", (bound["high"] + bound["low"]) / 2, persistent=False)
        self.register_buffer("action_half", (bound["high"] - bound["low"]) / 2, persistent=False)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loc, scale = self.net(tensordict.get("observation"))
        if interaction_type() is InteractionType.RANDOM:
            action = squashed_normal_sample(loc, scale, self.action_mid, self.action_half)[0]
        else:
            limit = 1.0 - torch.finfo(loc.dtype).resolution
            action = torch.tanh(loc).clamp(-limit, limit) * self.action_half + self.action_mid
        return tensordict.set("action", action)


class PaperSACLoss(SACLoss):
    """SACLoss configured as stable-baselines SAC (SAC v1, the paper's).

    `forward` computes SACLoss's first-version losses (same terms, same random draws in
    the same order: the value target's action, then the policy's) straight on the
    tensors: the policy network runs once on s and serves both draws, both draws go
    through one batched pass of the two Q networks, the two Q networks run as batched
    matrix products over their stacked parameters, and the target value network alone
    gives V'(s') (SACLoss's value estimator also runs the policy on s' and discards it).
    On these small networks (batch 64, one CPU thread) the forward takes about 0.8 ms
    against 6.9 ms on SACLoss's TensorDict path, which `reference_forward` keeps for tests.

    Args:
        gamma: discount. alpha_init: initial entropy coefficient (adapted towards
        target_entropy = -dim(A)).
    """

    def __init__(
        self,
        actor: ProbabilisticActor,
        qvalue: ValueOperator,
        value: ValueOperator,
        *,
        gamma: float = 0.99,
        alpha_init: float = 1.0,
    ) -> None:
        super().__init__(
            actor,
            qvalue,
            value,
            num_qvalue_nets=2,
            loss_function="l2",
            alpha_init=alpha_init,
            target_entropy="auto",
            delay_value=True,
            delay_qvalue=False,
        )
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        self.gamma = gamma
        # the policy's own network, observation -> (loc, scale), whose parameters are
        # actor_network_params' leaves; not registered, so the state_dict is SACLoss's
        self.__dict__["_policy_net"] = actor.module[0].module
        low, high = (
            actor.module[1].distribution_kwargs["low"],
            actor.module[1].distribution_kwargs["high"],
        )
        self.register_buffer("_action_mid", (high + low) / 2, persistent=False)
        self.register_buffer("_action_half", (high - low) / 2, persistent=False)
        for name in ("qvalue", "value"):
            mlp = getattr(self, f"{name}_network").module
            kinds = [type(m) for m in mlp]
            if kinds != [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear]:
                raise TypeError(
                    f"{name} network must be Linear-ReLU-Linear-ReLU-Linear, got {kinds}"
                )

    def reference_forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """TorchRL's SACLoss.forward (the TensorDict path), for comparison."""
        return super().forward(tensordict)

    def _squashed_sample(self, loc: Tensor, scale: Tensor) -> tuple[Tensor, Tensor]:
        return squashed_normal_sample(loc, scale, self._action_mid, self._action_half)

    def _layers(self, name: str) -> list[tuple[Tensor, Tensor]]:
        """(weight, bias) of each linear layer of `<name>_network_params`: the leaves
        themselves (updated in place by the optimiser, SoftUpdate and load_state_dict),
        looked up once; `_apply` (.to() and the like, which may replace them) clears this."""
        cache = self.__dict__.setdefault("_layer_cache", {})
        if name not in cache:
            params = getattr(self, f"{name}_network_params")
            cache[name] = [
                (params.get(("module", i, "weight")), params.get(("module", i, "bias")))
                for i in ("0", "2", "4")
            ]
        return cache[name]

    def _apply(self, *args, **kwargs):
        self.__dict__.pop("_layer_cache", None)
        return super()._apply(*args, **kwargs)

    @staticmethod
    def _q(layers: list[tuple[Tensor, Tensor]], obs: Tensor, action: Tensor) -> Tensor:
        """Both Q networks at once: obs, action [2, B, .] -> Q [2, B]."""
        x = torch.cat([obs, action], -1)
        for i, (weight, bias) in enumerate(layers):
            x = torch.baddbmm(bias.unsqueeze(-2), x, weight.transpose(-1, -2))
            if i < len(layers) - 1:
                x = F.relu(x)
        return x.squeeze(-1)

    @staticmethod
    def _v(layers: list[tuple[Tensor, Tensor]], obs: Tensor) -> Tensor:
        x = obs
        for i, (weight, bias) in enumerate(layers):
            x = F.linear(x, weight, bias)
            if i < len(layers) - 1:
                x = F.relu(x)
        return x.squeeze(-1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get("observation")
        action = tensordict.get("action")
        reward = tensordict.get(("next", "reward"))
        terminated = tensordict.get(("next", "terminated"))
        batch = obs.shape[0]
        nets = self.num_qvalue_nets
        alpha = self._alpha
        q_layers = self._layers("qvalue")
        # Q: each network on its half of the batch, towards r + gamma (1 - term) V'(s')
        with torch.no_grad():
            next_value = self._v(
                self._layers("target_value"), tensordict.get(("next", "observation"))
            )
            target = (reward + self.gamma * (~terminated).int() * next_value.unsqueeze(-1)).squeeze(
                -1
            )
        q_pred = self._q(
            q_layers,
            obs.reshape(nets, -1, obs.shape[-1]),
            action.reshape(nets, -1, action.shape[-1]),
        )
        loss_qvalue = F.mse_loss(q_pred, target.reshape(nets, -1), reduction="none").mean()
        # the policy on s: one draw for V's target (no gradient), one for the policy loss
        loc, scale = self._policy_net(obs)
        with torch.no_grad():
            value_action, value_log_prob = self._squashed_sample(loc.detach(), scale.detach())
        policy_action, log_prob = self._squashed_sample(loc, scale)
        q_min = self._q(
            [(weight.detach(), bias.detach()) for weight, bias in q_layers],
            torch.cat([obs, obs]).expand(nets, -1, -1),
            torch.cat([value_action, policy_action]).expand(nets, -1, -1),
        ).min(0)[0]
        value_target = q_min[:batch].detach() - alpha * value_log_prob
        loss_value = F.mse_loss(self._v(self._layers("value"), obs), value_target)
        loss_actor = (alpha * log_prob - q_min[batch:]).mean()
        log_prob = log_prob.detach()
        loss_alpha = (-self.log_alpha * (log_prob + self.target_entropy)).mean()
        return TensorDict(
            {
                "loss_actor": loss_actor,
                "loss_qvalue": loss_qvalue,
                "loss_alpha": loss_alpha,
                "loss_value": loss_value,
                "alpha": alpha,
                "entropy": -log_prob.mean(),
            },
            batch_size=[],
        )


class PolyakUpdate(SoftUpdate):
    """TorchRL's SoftUpdate (target <- (1 - tau) target + tau source) as one foreach
    lerp over all target leaves instead of one TensorDict operation per network."""

    def step(self) -> None:
        if not self.initialized:
            raise RuntimeError("PolyakUpdate must be initialized (init_()) before step()")
        pairs = self.__dict__.get("_pairs")
        if pairs is None:
            sources, targets = [], []
            for key, source in self._sources.items(True, True):
                key = key if isinstance(key, tuple) else (key,)
                sources.append(source.data)
                targets.append(self._targets.get(("target_" + key[0], *key[1:])).data)
            pairs = self.__dict__["_pairs"] = (targets, sources)
        torch._foreach_lerp_(*pairs, 1 - self.eps)
