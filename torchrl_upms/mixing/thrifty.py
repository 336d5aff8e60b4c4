"""ThriftyDAgger (Hoque et al., CoRL 2021): novelty and risk call the teacher in.

Control goes to the teacher where the learner's novelty (its uncertainty ``U_L``) exceeds
``delta_h`` or its risk (``1 - Q(s, a_L)``, :class:`~torchrl_upms.mixing.safety_critic.
SafetyCritic`) exceeds ``beta_h``, and the teacher acts on that state already. While it
drives, its action is known: control comes back after the first step where the learner's
action is within ``delta_r`` (squared distance) of the teacher's and the risk is below
``beta_r``; on that step the teacher's action runs and is labelled. The thresholds are set
after every episode for a target switch rate ``alpha_h`` (the rule's knob) over the states
the robot drove; the critic is refitted then too. Label rule: teacher-controlled steps.

As the reference implementation (ryanhoque/thriftydagger at 5f4aec2,
``thrifty/algos/thriftydagger.py``): a switch-in hands the same state to the expert (lines
405-415, ``continue``); every expert step is labelled, the switch-back tested on it, and the
expert's action executed on the switch-back step too (lines 386-403).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.mixing._shared import in_control, refuse_discrete, require_spec
from torchrl_upms.mixing.base import MixPolicyBase
from torchrl_upms.mixing.decision import Decision
from torchrl_upms.mixing.query import TeacherQuery
from torchrl_upms.mixing.safety_critic import critic_for


class ThriftyDAggerPolicy(MixPolicyBase):
    """ThriftyDAgger's switching rule over a safety critic (:class:`~torchrl_upms.mixing.
    safety_critic.SafetyCritic`).

    Args:
        teacher, learner: as in :class:`~torchrl_upms.mixing.base.MixPolicyBase`.
        alpha_h: the target switch rate: the share of the robot-driven states that call the
            teacher in (0.1 in the paper).
        gamma: the critic's discount.
        observation_spec: the env's unbatched observation spec (sizes the critic).
        action_spec: the action's spec (its size sizes the critic).
        critic_seed: the critic's weights and draws (default: ``torch.initial_seed()``).
        **kwargs: passed to the base.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, Composite, Unbounded
        >>> from torchrl_upms.envs.pendulum import make_pendulum_teacher
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> policy = ThriftyDAggerPolicy(
        ...     make_pendulum_teacher(), make_state_learner(3, action_dim=1),
        ...     observation_spec=Composite(observation=Unbounded(shape=(3,))),
        ...     action_spec=Bounded(-2.0, 2.0, shape=(1,)))
        >>> td = TensorDict({"observation": torch.randn(4, 3),
        ...                  ("teacher", "in_control"): torch.zeros(4, 1, dtype=torch.bool)}, [4])
        >>> policy(td)["mix", "source"].flatten().tolist()  # not fitted yet: all novel
        [0, 0, 0, 0]
    """

    def __init__(
        self,
        teacher,
        learner,
        *,
        alpha_h: float = 0.1,
        gamma: float = 0.9,
        observation_spec=None,
        action_spec=None,
        critic_seed: int | None = None,
        **kwargs,
    ) -> None:
        require_spec(type(self), observation_spec)
        super().__init__(teacher, learner, action_spec=action_spec, **kwargs)
        refuse_discrete(
            self, "its safety critic Q(s, a) and its switch-back gap take a continuous action"
        )
        self.critic = critic_for(
            self, learner, observation_spec, critic_seed, alpha_h=alpha_h, gamma=gamma
        )

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        critic = self.critic
        learner_action = tensordict.get(keys.LEARNER_ACTION)
        risk = critic.risk(tensordict, learner_action)
        called = (u_l > critic.delta_h) | (risk > critic.beta_h)
        drives = in_control(tensordict, type(self).__name__) | called
        expert = query(drives)  # the teacher drives these rows: its action is known
        gap = ((learner_action - expert) ** 2).sum(-1, keepdim=True)
        hand_back = (gap < critic.delta_r) & (risk < critic.beta_r)
        return Decision.gate(drives, u_t, u_l, hands_back=hand_back)

    def on_episode_start(self) -> None:
        """The critic counts this episode's robot-driven states unless the teacher drives
        alone (the protocol's first episode)."""
        super().on_episode_start()
        self.critic.robot_episode = not self.teacher_only
