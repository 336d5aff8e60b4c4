"""SafeDAgger and LazyDAgger: a discrepancy classifier decides who drives.

* :class:`SafeDAggerPolicy` (Zhang & Cho, AAAI 2017): the teacher acts where the classifier
  says the learner is more than ``tau`` off (``c(s) > 0.5``), else the learner.
* :class:`LazyDAggerPolicy` (Hoque et al., CASE 2021): the same classifier calls the teacher
  in (above ``beta_h``); the teacher keeps control until the measured gap between the
  learner's action and its own falls below a release level, with Gaussian noise on the
  executed teacher action meanwhile (the label stays clean).

Both own a :class:`~torchrl_upms.mixing.discrepancy.DiscrepancyClassifier` (an
:class:`~torchrl_upms.mixing.episode_models.EpisodeModel` the trainer fits after every episode), so
they need the env's observation spec.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Bounded

from torchrl_upms import keys
from torchrl_upms.mixing._shared import default_seed, in_control, refuse_discrete, require_spec
from torchrl_upms.mixing.base import MixPolicyBase
from torchrl_upms.mixing.decision import Decision
from torchrl_upms.mixing.discrepancy import DiscrepancyClassifier
from torchrl_upms.mixing.query import TeacherQuery
from torchrl_upms.modules.discrete_actions import action_distance


class SafeDAggerPolicy(MixPolicyBase):
    """SafeDAgger: the teacher acts where ``c(s) > 0.5``; ``c`` predicts a discrepancy > tau.

    In the protocol's teacher-only episode (the demonstrations) a share ``holdout`` of the
    rows is marked ``("mix", "held_out")``: the label rule keeps them out of the learner's
    dataset, and the classifier measures on them how far off the learner is on states it never
    trained on (LazyDAgger's code holds out 30% of its demonstrations so, ryanhoque/
    thriftydagger at 5f4aec2, ``thrifty/algos/lazydagger.py`` lines 138-145; SafeDAgger's
    ``D_safe``). The mark is False on every other row.

    Args:
        teacher, learner: as in :class:`~torchrl_upms.mixing.base.MixPolicyBase`.
        tau: the discrepancy (action-space norm) the classifier predicts: the rule's knob.
        observation_spec: the env's unbatched observation spec (sizes the classifier).
        holdout: the share of the demonstrations kept for the classifier alone, in ``[0, 1)``.
        classifier_steps: the classifier's Adam steps per fit (LazyDAgger's code: 2500).
        classifier_seed: its initial weights, shuffles and held-out draws (default:
            ``torch.initial_seed()``, the run's seed, without drawing from the global RNG).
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
        holdout: float = 0.3,
        classifier_steps: int = 2500,
        classifier_seed: int | None = None,
        **kwargs,
    ) -> None:
        require_spec(type(self), observation_spec)
        super().__init__(teacher, learner, **kwargs)
        seed = default_seed(classifier_seed)
        self.classifier = DiscrepancyClassifier(
            learner, observation_spec, tau=tau, seed=seed, holdout=holdout, steps=classifier_steps
        )
        self.out_keys = [*self.out_keys, keys.MIX_HELD_OUT]
        self._spec[keys.MIX_HELD_OUT] = Binary(n=1, shape=(1,), dtype=torch.bool)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The rule's step (:meth:`MixPolicyBase.forward`), plus ``("mix", "held_out")``: in
        teacher-only episodes, the rows kept for the classifier alone (each with probability
        ``holdout``)."""
        out = super().forward(tensordict)  # the schedule is synced: teacher_only is current
        shape, device = (*tensordict.batch_size, 1), out.get(keys.MIX_SOURCE).device
        held_out = self.classifier.hold_out(shape, device) if self.teacher_only else None
        if held_out is None:
            held_out = torch.zeros(shape, dtype=torch.bool, device=device)
        out.set(keys.MIX_HELD_OUT, held_out)
        return out

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        unsafe = self.classifier.probability(tensordict) > 0.5
        return Decision.gate(unsafe, u_t, u_l)


class LazyDAggerPolicy(SafeDAggerPolicy):
    """LazyDAgger: SafeDAgger's classifier calls the teacher in; the measured gap hands back.

    Where the learner drives, control goes to the teacher where ``c(s) > beta_h``, and the
    teacher acts on that state already. While the teacher drives, its action is known, so
    the release is measured, not predicted: control comes back after the first step where
    ``||a_L - a*||^2 < tau_auto * tau^2``, and on that step the teacher's clean action runs
    (and is labelled). On the other teacher steps ``N(0, noise_std^2)`` is added to the
    executed action (clipped to the action spec's bounds when known); the label stays the
    teacher's clean action. Reads ``("teacher", "in_control")`` (the teacher state primer).

    As the reference implementation (ryanhoque/thriftydagger at 5f4aec2,
    ``thrifty/algos/lazydagger.py``): the switch-in on the classifier, after which the same
    state is driven by the expert (lines 280-284); the release on the measured squared gap
    against ``tau_auto`` times the classifier's threshold, with the clean expert action
    executed on the release step and the noisy one otherwise, every expert step labelled
    (lines 261-279; ``tau_auto = 0.25``, line 102). Where we differ: our classifier
    predicts "unsafe" (the reference's predicts "safe" and switches at ``P(safe) < 0.5``,
    our ``beta_h = 0.5``); ``tau`` is a Euclidean norm in action units, so the reference's
    squared threshold (``tau_sup`` times the squared action range, line 125) is ``tau^2``
    here; the noise is a standard deviation (the reference's ``noise`` scales a covariance,
    0 by default).

    Args:
        beta_h: the switch-to-teacher threshold on ``c(s)``: the rule's knob.
        tau_auto: the release level, a share of ``tau^2``, in ``(0, 1]``.
        noise_std: the injected noise, in action units.
        tau, observation_spec, classifier_seed: as :class:`SafeDAggerPolicy`.
        **kwargs: as :class:`SafeDAggerPolicy`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Composite, Unbounded
        >>> from torchrl_upms import keys
        >>> from torchrl_upms.envs.pendulum import make_pendulum_teacher
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> policy = LazyDAggerPolicy(
        ...     make_pendulum_teacher(), make_state_learner(3, action_dim=1), noise_std=0.0,
        ...     observation_spec=Composite(observation=Unbounded(shape=(3,))))
        >>> held = torch.ones(2, 1, dtype=torch.bool)  # the teacher drove the last step
        >>> td = TensorDict({"observation": torch.randn(2, 3), keys.TEACHER_IN_CONTROL: held}, [2])
        >>> policy.classifier.tau = 1e3  # every gap is below the release level
        >>> out = policy(td)
        >>> out["mix", "source"].flatten().tolist(), out["next", "teacher", "in_control"].any()
        ([0, 0], tensor(False))
    """

    def __init__(
        self,
        teacher,
        learner,
        *,
        beta_h: float = 0.5,
        tau_auto: float = 0.25,
        noise_std: float = 0.1,
        **kwargs,
    ) -> None:
        if not 0.0 <= beta_h <= 1.0:
            raise ValueError(f"LazyDAgger needs 0 <= beta_h <= 1 (on c(s)), got {beta_h!r}.")
        if not 0.0 < tau_auto <= 1.0:
            raise ValueError(f"tau_auto (a share of tau^2) must be in (0, 1], got {tau_auto!r}.")
        if not noise_std >= 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std!r}.")
        super().__init__(teacher, learner, **kwargs)
        self.beta_h, self.tau_auto = float(beta_h), float(tau_auto)
        self.noise_std = float(noise_std)
        if self.noise_std > 0:
            refuse_discrete(
                self, "its noise on the teacher's action is Gaussian (pass noise_std=0)"
            )

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        held = in_control(tensordict, type(self).__name__)
        drives = held | (self.classifier.probability(tensordict) > self.beta_h)
        expert = query(drives)  # the teacher drives these rows: its action is known
        learner = tensordict.get(keys.LEARNER_ACTION)
        if self.discrete is None:
            gap = ((learner - expert) ** 2).sum(-1, keepdim=True)
        else:  # 1 where the two actions differ
            gap = action_distance(learner, expert, self.discrete, len(tensordict.batch_size))
        release = gap < self.tau_auto * self.classifier.tau**2
        return Decision.gate(drives, u_t, u_l, hands_back=release)

    def executed(self, action: torch.Tensor, teacher_holds: torch.Tensor) -> torch.Tensor:
        if self.noise_std == 0 or self.teacher_only:
            return action
        noisy = action + self.noise_std * torch.randn_like(action)
        spec = self.spec.get(keys.ACTION, None)
        if isinstance(spec, Bounded):
            noisy = noisy.clamp(spec.space.low.to(noisy), spec.space.high.to(noisy))
        return torch.where(teacher_holds, noisy, action)
