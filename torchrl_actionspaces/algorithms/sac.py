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

from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, ValueEstimators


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


class PaperSACLoss(SACLoss):
    """SACLoss configured as stable-baselines SAC (SAC v1, the paper's).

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
