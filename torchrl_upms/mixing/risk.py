"""RiskRationalMixPolicy: the learner's side of UPMS also carries the risk of its own action.

A learner can be confident and wrong: its interval is narrow while its action takes the robot
off the road. ThriftyDAgger's safety critic
(:class:`~torchrl_upms.mixing.safety_critic.SafetyCritic`, trained after every episode on every
collected transition) estimates that: ``risk = 1 - Q(s, a_L)``, the discounted probability of
leaving the safe set under the learner. Here it enters the learner's uncertainty, in the unit of
:class:`~torchrl_upms.mixing.conformal.ConformalRationalMixPolicy` (1 = call the teacher in)::

    U_L = max(q_t * max_j sigma_L_j / tau, risk / risk_level)

so a state whose risk reaches ``risk_level`` (an absolute probability: the rule's knob) is
impossible with an absent teacher and calls it in, however narrow the interval, and with an
attending teacher a risky state leaves the learner less weight. Unlike ThriftyDAgger's
``beta_h`` (a quantile of the risk over the robot's states, so a fixed share of states calls
the teacher whether or not anything is risky) the level is absolute: where the critic has seen
no unsafe transition its risk stays near 0 and the rule is the conformal one.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.checks import check_real
from torchrl_upms.mixing._shared import refuse_discrete, require_spec
from torchrl_upms.mixing.conformal import ConformalRationalMixPolicy
from torchrl_upms.mixing.safety_critic import critic_for


class RiskRationalMixPolicy(ConformalRationalMixPolicy):
    """:class:`ConformalRationalMixPolicy` whose ``U_L`` also rises with the critic's risk.

    Args:
        teacher, learner: as in :class:`ConformalRationalMixPolicy`.
        risk_level: the risk of the learner's action (``1 - Q``, in ``(0, 1]``) at which the
            teacher is called in.
        gamma: the critic's discount.
        observation_spec: the env's unbatched observation spec (sizes the critic).
        action_spec: the action's spec (its size sizes the critic).
        critic_seed: the critic's weights and draws (default: ``torch.initial_seed()``).
        **kwargs: passed to :class:`ConformalRationalMixPolicy`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, Composite, Unbounded
        >>> from torchrl_upms.envs.pendulum import make_pendulum_teacher
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> policy = RiskRationalMixPolicy(
        ...     make_pendulum_teacher(), make_state_learner(3, action_dim=1), tau=0.2,
        ...     observation_spec=Composite(observation=Unbounded(shape=(3,))),
        ...     action_spec=Bounded(-2.0, 2.0, shape=(1,)))
        >>> td = policy(TensorDict({"observation": torch.randn(4, 3)}, [4]))
        >>> td["conformal", "uncertainty"].shape
        torch.Size([4, 1])
    """

    def __init__(
        self,
        teacher,
        learner,
        *,
        risk_level: float = 0.5,
        gamma: float = 0.9,
        observation_spec=None,
        action_spec=None,
        critic_seed: int | None = None,
        **kwargs,
    ) -> None:
        require_spec(type(self), observation_spec)
        check_real("risk_level", risk_level, 0.0, 1.0, low_open=True)
        super().__init__(teacher, learner, action_spec=action_spec, **kwargs)
        refuse_discrete(
            self,
            "its safety critic Q(s, a) takes a continuous action",
        )
        self.risk_level = float(risk_level)
        self.critic = critic_for(self, learner, observation_spec, critic_seed, gamma=gamma)

    def calibrated_uncertainty(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``max(q_t * max_j sigma_j / tau, risk / risk_level)`` ``[*B, 1]``."""
        interval = super().calibrated_uncertainty(tensordict)
        risk = self.critic.risk(tensordict, tensordict.get(keys.LEARNER_ACTION))
        return torch.maximum(interval, risk.reshape(interval.shape) / self.risk_level)

    def on_episode_start(self) -> None:
        """The critic's robot states count from the first episode the robot drives."""
        super().on_episode_start()
        self.critic.robot_episode = not self.teacher_only
