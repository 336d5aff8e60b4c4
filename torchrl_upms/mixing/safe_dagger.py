"""SafeDAgger and LazyDAgger: a discrepancy classifier decides who drives.

* :class:`SafeDAggerPolicy` (Zhang & Cho, AAAI 2017): the teacher acts where the classifier
  says the learner is more than ``tau`` off (``c(s) > 0.5``), else the learner.
* :class:`LazyDAggerPolicy` (Hoque et al., CASE 2021): the same classifier with hysteresis
  (control goes to the teacher above ``beta_h``, comes back below ``beta_r``) and Gaussian
  noise on the executed teacher action (the label stays clean).

Both own a :class:`~torchrl_upms.mixing.discrepancy.DiscrepancyClassifier` (an
:class:`~torchrl_upms.mixing.episode_models.EpisodeModel` the trainer fits after every episode), so
they need the env's observation spec.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded

from torchrl_upms import keys
from torchrl_upms.mixing._shared import default_seed, in_control, require_spec
from torchrl_upms.mixing.base import MixPolicyBase
from torchrl_upms.mixing.decision import Decision
from torchrl_upms.mixing.discrepancy import DiscrepancyClassifier
from torchrl_upms.mixing.query import TeacherQuery


class SafeDAggerPolicy(MixPolicyBase):
    """SafeDAgger: the teacher acts where ``c(s) > 0.5``; ``c`` predicts a discrepancy > tau.

    Args:
        teacher, learner: as in :class:`~torchrl_upms.mixing.base.MixPolicyBase`.
        tau: the discrepancy (action-space norm) the classifier predicts: the rule's knob.
        observation_spec: the env's unbatched observation spec (sizes the classifier).
        classifier_seed: its initial weights and shuffles (default: ``torch.initial_seed()``,
            the run's seed, without drawing from the global RNG).
        **kwargs: passed to the base.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_upms.envs.pendulum import make_pendulum_teacher
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> from torchrl.data import Composite, Unbounded
        >>> spec = Composite(observation=Unbounded(shape=(3,)))
        >>> policy = SafeDAggerPolicy(
        ...     make_pendulum_teacher(), make_state_learner(3, action_dim=1), observation_spec=spec)
        >>> td = policy(TensorDict({"observation": torch.randn(4, 3)}, [4]))
        >>> td["mix", "source"].shape, sorted(policy.classifier.state_dict())[:2]
        (torch.Size([4, 1]), ['_extra_state', 'net.0.bias'])
    """

    def __init__(
        self,
        teacher,
        learner,
        *,
        tau: float = 0.1,
        observation_spec=None,
        classifier_seed: int | None = None,
        **kwargs,
    ) -> None:
        require_spec(type(self), observation_spec)
        super().__init__(teacher, learner, **kwargs)
        seed = default_seed(classifier_seed)
        self.classifier = DiscrepancyClassifier(learner, observation_spec, tau=tau, seed=seed)

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        unsafe = self.classifier.probability(tensordict) > 0.5
        return Decision.gate(unsafe, u_t, u_l)


class LazyDAggerPolicy(SafeDAggerPolicy):
    """LazyDAgger: SafeDAgger's classifier with hysteresis and noise injection.

    Control goes to the teacher where ``c(s) > beta_h`` and comes back to the learner only
    where ``c(s) < beta_r``; while the teacher drives, ``N(0, noise_std^2)`` is added to the
    executed action (clipped to the action spec's bounds when known), the label stays the
    teacher's clean action. Reads ``("teacher", "in_control")`` (the teacher state primer).

    Args:
        beta_h: the switch-to-teacher threshold on ``c(s)``: the rule's knob.
        beta_r: the switch-back threshold, ``< beta_h``.
        noise_std: the injected noise, in action units.
        tau, observation_spec, classifier_seed, **kwargs: as :class:`SafeDAggerPolicy`.
    """

    def __init__(
        self,
        teacher,
        learner,
        *,
        beta_h: float = 0.5,
        beta_r: float = 0.25,
        noise_std: float = 0.1,
        **kwargs,
    ) -> None:
        if not 0.0 <= beta_r < beta_h <= 1.0:
            raise ValueError(f"LazyDAgger needs 0 <= beta_r < beta_h <= 1, got {beta_r}, {beta_h}.")
        if not noise_std >= 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std!r}.")
        super().__init__(teacher, learner, **kwargs)
        self.beta_h, self.beta_r, self.noise_std = float(beta_h), float(beta_r), float(noise_std)

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        c = self.classifier.probability(tensordict)
        held = in_control(tensordict, type(self).__name__)
        teacher_acts = torch.where(held, c >= self.beta_r, c > self.beta_h)
        return Decision.gate(teacher_acts, u_t, u_l)

    def executed(self, action: torch.Tensor, teacher_acts: torch.Tensor) -> torch.Tensor:
        if self.noise_std == 0 or self.teacher_only:
            return action
        noisy = action + self.noise_std * torch.randn_like(action)
        spec = self.spec.get(keys.ACTION, None)
        if isinstance(spec, Bounded):
            noisy = noisy.clamp(spec.space.low.to(noisy), spec.space.high.to(noisy))
        return torch.where(teacher_acts, noisy, action)
