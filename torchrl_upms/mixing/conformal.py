"""ConformalRationalMixPolicy: UPMS whose learner uncertainty is a conformally calibrated interval.

The learner's raw ``U_L`` (an MC-dropout variance) is not in any unit the teacher shares, and
under distribution shift it is over-confident. Here ``U_L`` is replaced by the half-width of
the learner's interval ``a_L +- q_t * sigma_L`` (``sigma_L``: the learner's per-dimension
standard deviation, ``("learner", "variance")``), calibrated online on the teacher's labels as
they arrive (:class:`~torchrl_upms.mixing.quantile_tracking.IntermittentQuantileTracker`, the
IQT update of ConformalDAgger), relative to ``tau``: the action deviation the teacher
tolerates::

    U_L = q_t * max_j (sigma_L_j / tau)

so ``U_L = 1`` where the calibrated interval reaches the tolerance. The rule's ``k`` and ``eps``
are fixed by that unit: ``alpha_L = 1/2`` at ``U_L = 1/2`` (``k = 2 atanh(1/2)``) and ``eps =
f(1)``, so with an absent teacher (``alpha_T = 0``) the state is impossible, and the teacher
is called in, exactly where the interval reaches the tolerance. With ``graded`` the absent
teacher's ``U_T`` falls with its distance to its gate in the same unit (``U_T = 1/2`` at half
the gate's distance, :func:`~torchrl_upms.modules.teachers.graded_uncertainty`).

On a discrete action spec (a categorical learner, :mod:`~torchrl_upms.modules.discrete_actions`)
the interval is a prediction set: the score of a label is ``1 - p_L(label)`` (the learner's mean
probability of the teacher's action: the LAC score of Sadinle, Lei and Wasserman 2019, "Least
Ambiguous Set-Valued Classifiers with Bounded Error Levels"), the set ``C_q = {a : 1 - p_L(a)
<= q_t}`` (with the learner's own action always in it), and ``U_L = |C_q| - 1``: 0 where the
calibrated set is the learner's action alone, ``>= 1`` (the state is impossible, the teacher
is called in) where two or more actions are plausible at the target coverage. ``tau`` plays
no part there; ``lr`` and ``q_init`` default to 0.5 (scores lie in ``[0, 1]``).

Each labelled step (the teacher acted, or every step under ``query="every"``) updates the
quantile with weight ``1 / p``, ``p`` the probability the rule asked for that label (UA-RPM's
``p_T``, with UA-RS's hand-over to ``E'`` when an explorer is given; 1 where the teacher held
control or the state was impossible). A row whose action is no command the teacher gave (an
:class:`~torchrl_upms.contracts.IntermittentTeacher`: a person who did not hold the takeover,
a fleet robot no teacher attends) is no label and moves nothing. The coverage reached (plain
and weighted, per episode and for the run) is in every episode's metrics
(``conformal_coverage_*``). Episode 0 (the teacher alone, an untrained learner) updates
nothing. That coverage is reached by construction on any score sequence (the update
telescopes), and only on the steps the teacher drove: it is no evidence that the interval is
calibrated where the learner drives. ``audit=a`` labels a random share ``a`` of the learner's
own steps (:mod:`~torchrl_upms.mixing.conformal_audit`) and reports the coverage there
(``conformal_audit_coverage_*``); every episode's metrics also count the rows where the
interval itself called an absent teacher in (``conformal_interval_calls_episode``).

The sticky handback keeps the teacher while its gate holds; a teacher that attends while it is
in control (the lane's pure pursuit, ``U_T = 0`` in control) is then still present after its
gate released, and UA-RPM keeps it with ``p_T = 1 / (1 + alpha_L)`` per step: a tail past the
gate. ``release_on_gate=True`` ends it (the teacher counts as absent wherever its gate, without
its hold, is off), so the steps after the gate are the interval's to decide.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Literal

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Unbounded

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_positive
from torchrl_upms.contracts import IntermittentTeacher, TakeoverTeacher
from torchrl_upms.mixing import conformal_audit as audits
from torchrl_upms.mixing._shared import check_graded, graded_absence
from torchrl_upms.mixing.decision import Decision
from torchrl_upms.mixing.quantile_tracking import IntermittentQuantileTracker
from torchrl_upms.mixing.query import TeacherQuery
from torchrl_upms.mixing.upms import RationalMixPolicy

CONFORMAL_K = 2.0 * math.atanh(0.5)  # f(1/2) = 1/2
CONFORMAL_EPS = 1.0 - math.tanh(CONFORMAL_K)  # f(1) = 0.2: the interval at the tolerance
GRADED_SCALE = 0.5  # U_T = 1/2 at half the gate's distance, as U_L at half the tolerance
SIGMA_FLOOR = 1e-6
QUERY_RULES = ("acting", "every")


class ConformalRationalMixPolicy(RationalMixPolicy):
    """:class:`RationalMixPolicy` with the learner's side calibrated online (module docstring).

    Args:
        teacher, learner: as in :class:`RationalMixPolicy`; the learner must write
            ``("learner", "variance")`` (:class:`~torchrl_upms.modules.mc_dropout.
            MCDropoutUncertainty`, :class:`~torchrl_upms.modules.ensemble.EnsembleUncertainty`);
            with ``graded`` the teacher must have ``gate_ratio(tensordict)``.
        tau: the action deviation the teacher tolerates (action units, ``> 0``): the interval
            half-width at which the teacher is called in.
        alpha: the target miscoverage of the interval.
        lr, q_init, max_weight: the tracker's step size, starting quantile and weight clip
            (``lr`` and ``q_init`` default to 2.0 and 1.0; on a discrete action to 0.5 and 0.5).
        graded: a graded teacher uncertainty instead of ``inf`` while it is absent.
        query: ``"acting"`` (labels where the teacher acts, with probability ``p``) or
            ``"every"`` (every row is labelled, ``p = 1``). ``"attentive"`` is refused: its
            label probability is the teacher's own attention, which the rule cannot weigh.
        k, eps: default to the unit above (:data:`CONFORMAL_K`, :data:`CONFORMAL_EPS`).
        audit: the share of the learner's own steps labelled at random (``[0, 1)``, 0: none;
            ``1 / audit <= max_weight``), :mod:`~torchrl_upms.mixing.conformal_audit`.
        release_on_gate: a teacher with a ``gate()`` counts as absent wherever its gate is off
            (no sticky tail past the gate; module docstring).
        **kwargs: passed to :class:`RationalMixPolicy` (``handback``, ``release``,
            ``explorer``...).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_upms.envs.pendulum import make_pendulum_teacher
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> policy = ConformalRationalMixPolicy(
        ...     make_pendulum_teacher(), make_state_learner(3, action_dim=1), tau=0.2)
        >>> td = policy(TensorDict({"observation": torch.randn(4, 3)}, [4]))
        >>> td["conformal", "q"].flatten().tolist()  # before any label
        [1.0, 1.0, 1.0, 1.0]
        >>> bool((td["conformal", "uncertainty"] > 0).all())
        True
    """

    def __init__(
        self,
        teacher,
        learner,
        *,
        tau: float = 0.1,
        alpha: float = 0.1,
        lr: float | None = None,
        q_init: float | None = None,
        max_weight: float = 10.0,
        graded: bool = False,
        query: Literal["acting", "every"] = "acting",
        k: float = CONFORMAL_K,
        eps: float = CONFORMAL_EPS,
        audit: float = 0.0,
        release_on_gate: bool = False,
        **kwargs,
    ) -> None:
        if query not in QUERY_RULES:
            raise ValueError(
                f"ConformalRationalMixPolicy takes query in {QUERY_RULES}, got {query!r}: a "
                "label asked because the teacher attends has a probability the rule cannot weigh."
            )
        check_positive("tau", tau)
        self.audit = audits.check_audit(audit, query, max_weight)
        check_bool("release_on_gate", release_on_gate)
        if release_on_gate and not isinstance(teacher, TakeoverTeacher):
            raise ValueError(
                f"release_on_gate reads the teacher's gate(), which {type(teacher).__name__} "
                "does not have."
            )
        super().__init__(teacher, learner, query=query, k=k, eps=eps, **kwargs)
        if graded:
            check_graded(type(self).__name__, teacher)
        self.tau, self.graded, self.release_on_gate = float(tau), bool(graded), release_on_gate
        default_lr, default_q = (2.0, 1.0) if self.discrete is None else (0.5, 0.5)
        lr = default_lr if lr is None else lr
        q_init = default_q if q_init is None else q_init
        self.tracker = IntermittentQuantileTracker(alpha, lr, q_init, max_weight, self.audit > 0)
        new = {
            keys.CONFORMAL_Q: Unbounded(shape=(1,)),
            keys.CONFORMAL_UNCERTAINTY: Unbounded(shape=(1,)),
            keys.CONFORMAL_MISS: Binary(n=1, shape=(1,), dtype=torch.bool),
            keys.CONFORMAL_WEIGHT: Unbounded(shape=(1,)),
            keys.CONFORMAL_UPDATE: Unbounded(shape=(1,)),
        }
        if self.audit > 0:
            new[keys.CONFORMAL_AUDIT] = Binary(n=1, shape=(1,), dtype=torch.bool)
        for key, spec in new.items():
            self._spec[key] = spec
        self.out_keys = [*self.out_keys, *new]
        self._pending: tuple[torch.Tensor, torch.Tensor] | None = None

    # ------------------------------------------------------------------ the two sides
    def weighed_uncertainty(self, tensordict: TensorDictBase, u_t: torch.Tensor) -> torch.Tensor:
        """With ``release_on_gate``, ``U_T = inf`` where the gate is off; with ``graded``, an
        absent teacher's ``U_T`` falls with its distance to the gate."""
        if self.release_on_gate:
            teacher: TakeoverTeacher = self.teacher  # type: ignore[assignment]  # checked at init
            gate = teacher.gate(tensordict).reshape(u_t.shape).to(u_t.device)
            u_t = torch.where(gate, u_t, torch.inf)
        if not self.graded:
            return u_t
        return graded_absence(self.teacher, tensordict, u_t, GRADED_SCALE)

    def sigma(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The learner's per-dimension standard deviation ``[*B, A]`` (floored)."""
        variance = tensordict.get(keys.LEARNER_VARIANCE, None)
        if variance is None:
            raise KeyError(
                f"{type(self).__name__} reads {keys.LEARNER_VARIANCE!r} (the learner's spread "
                "per action dim), which the learner did not write: use MCDropoutUncertainty or "
                "EnsembleUncertainty."
            )
        return variance.clamp_min(0.0).sqrt().clamp_min(SIGMA_FLOOR)

    def calibrated_uncertainty(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``U_L = q_t * max_j sigma_j / tau`` ``[*B, 1]``; on a discrete action the calibrated
        set's size less one (module docstring)."""
        q = self.tracker.current().float()
        if self.discrete is not None:
            probs = self.probs(tensordict)
            plausible = (1.0 - probs) <= q
            top = torch.nn.functional.one_hot(probs.argmax(-1), probs.shape[-1]).bool()
            return ((plausible | top).sum(-1, keepdim=True) - 1).float()
        return q * (self.sigma(tensordict) / self.tau).amax(-1, keepdim=True)

    def probs(self, tensordict: TensorDictBase) -> torch.Tensor:
        """A categorical learner's mean probabilities ``[*B, n]``."""
        probs = tensordict.get(keys.LEARNER_PROBS, None)
        if probs is None:
            raise KeyError(
                f"{type(self).__name__} on a discrete action reads {keys.LEARNER_PROBS!r}, which "
                "the learner did not write: use a categorical learner (make_state_learner(..., "
                "action_spec=env.action_spec))."
            )
        return probs

    def scores(self, out: TensorDictBase) -> torch.Tensor:
        """Each row's normalised score ``[*B, 1]`` against the teacher's action (any value
        where it gave none): ``max_j |a_T - a_L|_j / sigma_j``, or ``1 - p_L(a_T)``."""
        if self.discrete is not None:
            probs = self.probs(out)
            index = self.discrete.index(out.get(keys.TEACHER_ACTION), len(out.batch_size))
            return 1.0 - probs.gather(-1, index.unsqueeze(-1))
        error = (out.get(keys.TEACHER_ACTION) - out.get(keys.LEARNER_ACTION)).abs()
        return (error / self.sigma(out)).amax(-1, keepdim=True)

    # ------------------------------------------------------------------ the rule
    def weighed_learner_uncertainty(
        self, tensordict: TensorDictBase, u_l: torch.Tensor
    ) -> torch.Tensor:
        """The calibrated ``U_L`` (:meth:`calibrated_uncertainty`) instead of the reported one."""
        return self.calibrated_uncertainty(tensordict).reshape(u_l.shape)

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        """UA-RPM on the calibrated ``u_l``; the label probability goes to :meth:`advance`."""
        decision = super().decide(tensordict, u_t, u_l, query)
        p_label = self.acting_probability(tensordict, decision, u_t, u_l)
        return replace(decision, rule_state=(u_l, p_label))

    def acting_probability(
        self, tensordict: TensorDictBase, decision: Decision, u_t: torch.Tensor, u_l: torch.Tensor
    ) -> torch.Tensor:
        """The probability the teacher acts on each row under the rule (the label's ``p``,
        :func:`~torchrl_upms.mixing.conformal_audit.acting_probability`)."""
        return audits.acting_probability(self, tensordict, decision, u_t, u_l)

    def advance(self, rule_state) -> None:
        self._pending = rule_state  # read by forward once the labels are known

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The rule's step (:meth:`MixPolicyBase.forward`), then this step's conformal keys
        written and the working quantile moved on the rows the teacher labelled."""
        self._pending = None
        out = super().forward(tensordict)
        with torch.no_grad():
            return self._calibrate(out)

    def given(self, out: TensorDictBase) -> torch.Tensor:
        """Bool ``[*B, 1]``: where the teacher's action is a label it gave. An
        :class:`~torchrl_upms.contracts.IntermittentTeacher` (a person, a fleet) answers
        ``gave_label`` on this step's rows (the rows the trainer keeps,
        :func:`~torchrl_upms.trainers.aggregation.keep_given_labels`); any other teacher's
        every action is one."""
        shape = (*out.batch_size, 1)
        if not isinstance(self.teacher, IntermittentTeacher):
            return torch.ones(shape, dtype=torch.bool, device=out.device)
        return self.teacher.gave_label(out.unsqueeze(-1)).reshape(shape).bool()

    def _calibrate(self, out: TensorDictBase) -> TensorDictBase:
        """Writes the conformal keys of this step and moves the working quantile."""
        shape = (*out.batch_size, 1)
        q = self.tracker.current().float().expand(shape).clone()
        audited = torch.zeros(shape, dtype=torch.bool, device=q.device)
        if self._pending is None:  # the teacher alone (episode 0): nothing is calibrated
            calibrated = self.calibrated_uncertainty(out).reshape(shape)
            labelled = torch.zeros(shape, dtype=torch.bool, device=q.device)
            p_label = torch.ones(shape, device=q.device)
        else:
            calibrated, p_label = self._pending
            given = self.given(out)
            labelled = out.get(keys.TEACHER_QUERIED).reshape(shape).bool() & given
            if self.query == "every":
                p_label = torch.ones_like(p_label)
            if self.audit > 0:
                audited = audits.draw_audit(out, labelled, given, self.audit)
                audits.ask_audit(self, out, audited)
                labelled = labelled | audited
                p_label = audits.label_probability(p_label.reshape(shape), self.audit)
        self._pending = None
        if self.audit > 0:
            out.set(keys.CONFORMAL_AUDIT, audited)
        result = self.tracker.step(self.scores(out), labelled, p_label.reshape(shape))
        out.set(keys.CONFORMAL_Q, q)
        out.set(keys.CONFORMAL_UNCERTAINTY, calibrated.reshape(shape).float())
        out.set(keys.CONFORMAL_MISS, result["miss"])
        out.set(keys.CONFORMAL_WEIGHT, result["weight"])
        out.set(keys.CONFORMAL_UPDATE, result["update"])
        return out
