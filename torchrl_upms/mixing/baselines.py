"""The baselines' mixing rules (DAgger and kin, as run for the paper's Table I).

Each class is one rule: who acts on each row. Everything else (lazy teacher queries, the
explorer, the keys written) is the shared machinery of
:class:`~torchrl_upms.mixing.base.MixPolicyBase`. The ``alpha`` keys hold ``f(U)`` of each side
for information; ``p_teacher`` is the probability the teacher acts under the rule.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.contracts import TakeoverTeacher
from torchrl_upms.mixing._shared import is_deterministic
from torchrl_upms.mixing.base import MixPolicyBase
from torchrl_upms.mixing.decision import Decision
from torchrl_upms.mixing.query import TeacherQuery
from torchrl_upms.modules.discrete_actions import action_distance


class TeacherPolicy(MixPolicyBase):
    """Supervised learning: the teacher acts (and labels) on every row.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_upms.envs.pendulum import make_pendulum_teacher
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> policy = TeacherPolicy(make_pendulum_teacher(), make_state_learner(3, action_dim=1))
        >>> td = policy(TensorDict({"observation": torch.randn(4, 3)}, [4]))
        >>> td["mix", "source"].flatten().tolist(), td["teacher", "queried"].all().item()
        ([0, 0, 0, 0], True)
    """

    def __init__(self, teacher, learner, **kwargs) -> None:
        kwargs.setdefault("query", "every")
        super().__init__(teacher, learner, **kwargs)

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        acts = torch.ones_like(u_t, dtype=torch.bool)
        return Decision.gate(acts, u_t, u_l)


class BetaMixPolicy(MixPolicyBase):
    """DAgger: the teacher acts with probability ``beta_i = p ** (i - 1)`` in episode ``i >= 1``.

    Under a deterministic
    exploration type the teacher acts where ``beta >= 0.5``.

    Args:
        teacher, learner: as in :class:`~torchrl_upms.mixing.base.MixPolicyBase`.
        p: the decay of the schedule (0.99 in the paper's table).
        **kwargs: passed to the base (``query="every"`` is classic DAgger's label rule).
    """

    def __init__(self, teacher, learner, *, p: float = 0.99, **kwargs) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p!r}.")
        super().__init__(teacher, learner, **kwargs)
        self.p = float(p)
        self.beta = 1.0

    def on_episode_start(self) -> None:
        self.beta = self.p ** max(self.episode - 1, 0)

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        if is_deterministic():
            acts = torch.full_like(u_t, self.beta >= 0.5, dtype=torch.bool)
        else:
            acts = torch.rand_like(u_t) < self.beta
        return Decision.gate(acts, u_t, u_l, p_teacher=torch.full_like(u_t, self.beta))


class AggreVaTePolicy(BetaMixPolicy):
    """AggreVaTe: DAgger mixing before a switch time ``t``, the explorer at ``t``, then the teacher.

    ``t ~ U{0, ..., T - 1}`` is drawn per env at every episode start (``T`` the horizon given
    to :meth:`set_episode`); only teacher-controlled steps should be aggregated (its label
    rule). Needs an explorer.
    """

    def __init__(self, teacher, learner, *, explorer, **kwargs) -> None:
        if explorer is None:
            raise ValueError("AggreVaTePolicy needs an explorer (the action taken at t).")
        super().__init__(teacher, learner, explorer=explorer, **kwargs)
        self._t: torch.Tensor | None = None
        self._step: torch.Tensor | None = None

    def on_episode_start(self) -> None:
        super().on_episode_start()
        self._t = self._step = None

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        mixed = super().decide(tensordict, u_t, u_l, query)
        t, step = self._t, self._step
        if t is None or t.shape != u_t.shape:  # the episode's first step: draw the switch times
            if self.horizon is None:
                raise RuntimeError("AggreVaTePolicy needs set_episode(episode, horizon) first.")
            t = torch.randint(0, self.horizon, u_t.shape, device=u_t.device)
            step = torch.zeros_like(t)
        assert step is not None  # drawn with t
        source = torch.where(step < t, mixed.source, keys.SOURCE_TEACHER)
        source = torch.where(step == t, keys.SOURCE_EXPLORER, source)
        p_teacher = torch.where(step < t, mixed.p_teacher, (step > t).float())
        return Decision.by_rule(source, p_teacher, u_t, u_l, rule_state=(t, step + 1))

    def advance(self, rule_state: tuple[torch.Tensor, torch.Tensor]) -> None:
        """Keeps the switch times and the step count once the step is taken."""
        self._t, self._step = rule_state


class DropoutDAggerPolicy(MixPolicyBase):
    """DropoutDAgger as run for Table I: the teacher acts where the learner's MC-dropout
    variance of any action dim exceeds ``threshold`` (0.1), else the learner.

    Reads ``("learner", "variance")`` (per action dim), as written by
    :class:`~torchrl_upms.modules.mc_dropout.MCDropoutUncertainty`.
    """

    def __init__(self, teacher, learner, *, threshold: float = 0.1, **kwargs) -> None:
        super().__init__(teacher, learner, **kwargs)
        self.threshold = float(threshold)

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        variance = tensordict.get(keys.LEARNER_VARIANCE, None)
        if variance is None:
            raise KeyError(
                f"DropoutDAggerPolicy reads {keys.LEARNER_VARIANCE!r}, which is missing."
            )
        acts = (variance > self.threshold).any(-1, keepdim=True)
        return Decision.gate(acts, u_t, u_l)


class EnsembleDAggerPolicy(MixPolicyBase):
    """EnsembleDAgger (Menda et al. 2019): the learner acts iff its mean is within ``tau`` of
    the teacher's action and its uncertainty (ensemble variance) is at most ``chi``.

    The decision needs the teacher's action, so the teacher is queried on every row.
    """

    def __init__(self, teacher, learner, *, tau: float = 0.1, chi: float = 0.01, **kwargs):
        kwargs.setdefault("query", "every")
        super().__init__(teacher, learner, **kwargs)
        self.tau, self.chi = float(tau), float(chi)

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        everywhere = torch.ones(tensordict.batch_size, dtype=torch.bool, device=u_t.device)
        expert = query(everywhere)
        learner = tensordict.get(keys.LEARNER_ACTION)  # a discrete action: 1 where they differ
        gap = action_distance(learner, expert, self.discrete, len(tensordict.batch_size))
        learner_ok = (gap <= self.tau) & (u_l <= self.chi)
        return Decision.gate(~learner_ok, u_t, u_l)


class TakeoverPolicy(MixPolicyBase):
    """HG-DAgger (Kelly et al. 2019): the gated teacher takes over where it decides to, else the
    learner drives; aggregate only takeover steps (its label rule).

    With a teacher that has a ``gate()`` (:class:`~torchrl_upms.contracts.TakeoverTeacher`,
    e.g. :class:`~torchrl_upms.modules.teachers.GatedTeacher`) the takeover follows the gate
    without the sticky hold: the hold keeps the teacher attending while
    it is in control, so under this rule, where nobody else hands control back, the teacher
    would keep it until the episode ends. The teacher releases control when its gate does
    (for the lane teacher: back within 4 cm of the lane centre). Other teachers take over
    wherever their uncertainty is finite.

    The teacher executes from the first gated step and for as long as its gate holds (EGPO's
    MetaDrive env executes from the second consecutive one, ``expert_guided_env.py`` lines
    180-189: not built here). As its reference runs it (HACO's
    ``haco/run_baselines/train_hg_dagger.py`` at 16aa2b3: a warm start on 30k demonstration
    steps, lines 19 and 54-64; a new 5-net ensemble fitted for 1000 epochs after each round of
    5k steps, lines 20-27 and 118-126; takeover steps aggregated, lines 94-100), the protocol
    gives it a longer warm start and rounds (``TrainerConfig.teacher_episodes``, ``fit_every``,
    ``refit="scratch"``) and the ensemble learner
    (:func:`~torchrl_upms.modules.models.make_ensemble_learner`); the MetaDrive table runs it
    so as ``hg-dagger@haco`` (``benchmarks/metadrive_table.py``).
    """

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        acts = torch.isfinite(u_t)
        if isinstance(self.teacher, TakeoverTeacher):
            acts = acts & self.teacher.gate(tensordict).reshape(u_t.shape).to(acts.device)
        return Decision.gate(acts, u_t, u_l)
