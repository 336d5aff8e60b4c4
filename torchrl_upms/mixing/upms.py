"""UPMS: uncertainty-aware rational policy mixing (UA-RPM) and sampling (UA-RS).

Each step and each env, the teacher ``T`` and the learner ``L`` report uncertainties
``U_T, U_L >= 0``. Their confidences are ``alpha = f(U) = 1 - tanh(k * U)`` and the teacher
acts with probability ``p_T = alpha_T / (alpha_T + alpha_L)``. When neither is confident
(``alpha_T + alpha_L <= eps``) the case is *impossible* and a designer's rule decides. With an
explorer, UA-RS then keeps the chosen component with probability ``w`` and otherwise hands
control to ``E'``: the teacher with probability ``alpha_T``, else the explorer.
"""

from __future__ import annotations

import numbers
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec

from torchrl_upms import keys
from torchrl_upms.contracts import LazyTeacher, TakeoverTeacher
from torchrl_upms.mixing._shared import check_k, check_values, in_control, is_deterministic
from torchrl_upms.mixing.base import MixPolicyBase
from torchrl_upms.mixing.decision import DEFAULT_K, Decision, confidence, pick
from torchrl_upms.mixing.query import TeacherQuery

ON_IMPOSSIBLE = ("teacher", "learner", "raise")
EXPLORE_WEIGHTS = ("chosen", "confidence")
HANDBACKS = ("sample", "sticky")
DEFAULT_EPS = 1e-6


def check_eps(eps: float) -> float:
    """``eps`` as a float, or a ``ValueError``: a threshold on ``alpha_T + alpha_L`` in
    ``[0, 2]`` (NaN would make no row impossible, whatever ``on_impossible`` says)."""
    if isinstance(eps, bool) or not isinstance(eps, numbers.Real) or not 0 <= eps <= 2:
        raise ValueError(f"eps must be a number in [0, 2] (alpha_T + alpha_L <= eps), got {eps!r}.")
    return float(eps)


def rational_weights(
    u_teacher: torch.Tensor,
    u_learner: torch.Tensor,
    k: float = DEFAULT_K,
    eps: float = DEFAULT_EPS,
    *,
    validate: bool = True,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """UA-RPM weights, elementwise over any (broadcastable) batch shape.

    Args:
        u_teacher: the teacher's uncertainty ``U_T >= 0``.
        u_learner: the learner's uncertainty ``U_L >= 0``.
        k: the safety coefficient, ``> 0`` (``inf``: a hard gate, see :func:`confidence`).
        eps: ``alpha_T + alpha_L <= eps`` is *impossible*; in ``[0, 2]``.
        validate: check the uncertainties (NaN or negative values raise).

    Returns:
        ``(alpha_teacher, alpha_learner, p_teacher, impossible)``. ``p_teacher =
        alpha_T / (alpha_T + alpha_L)`` where possible (so ``p_teacher + p_learner = 1``);
        where impossible it is 0.5 (no information) and the caller's rule decides.

    Raises:
        ValueError: NaN or negative uncertainties, ``k`` not > 0, ``eps`` not in ``[0, 2]``.

    Examples:
        >>> a_t, a_l, p_t, imp = rational_weights(
        ...     torch.tensor([0.0, 0.0, float("inf")]), torch.tensor([0.0, float("inf"), 0.0])
        ... )
        >>> p_t
        tensor([0.5000, 1.0000, 0.0000])
        >>> rational_weights(torch.tensor(float("inf")), torch.tensor(float("inf")))[3]
        tensor(True)
    """
    check_eps(eps)
    if validate:
        check_values(torch.as_tensor(u_teacher), "u_teacher")
        check_values(torch.as_tensor(u_learner), "u_learner")
    alpha_t = confidence(u_teacher, k, validate=False)
    alpha_l = confidence(u_learner, k, validate=False)
    alpha_t, alpha_l = torch.broadcast_tensors(alpha_t, alpha_l)
    total = alpha_t + alpha_l
    impossible = total <= eps
    p_teacher = torch.where(
        impossible,
        torch.full_like(total, 0.5),
        alpha_t / total.clamp_min(torch.finfo(total.dtype).tiny),
    )
    return alpha_t, alpha_l, p_teacher, impossible


class RationalMixPolicy(MixPolicyBase):
    """Picks, per step and per env, whether the teacher, the learner or an explorer acts.

    The policy runs the teacher's uncertainty step and the learner, computes the UA-RPM
    weights (:func:`rational_weights`), samples the source (under a RANDOM or no exploration
    type) or takes the larger confidence (DETERMINISTIC/MODE/MEAN/MEDIAN, teacher on ties),
    applies UA-RS if an explorer is given, asks the teacher for an action only on the rows
    that need one, and writes the executed ``"action"``.

    A row *queries* the teacher (``("teacher", "queried")``) when the teacher acts there or,
    with ``query="attentive"`` (default, the authors' protocol), when it is attentive
    (finite ``U_T``) and so gives a label. Elsewhere ``("teacher", "action")`` is zero.

    It also writes ``("next", "teacher", "in_control")`` (did the teacher act?), which
    :func:`~torchrl_upms.modules.teachers.teacher_state_primer` carries to the next step for sticky
    teachers.

    Args:
        teacher: a :class:`~torchrl_upms.contracts.LazyTeacher` (lazy: its ``action_step`` runs
            only on ``td[mask]``) or any module writing ``("teacher", "action")`` and
            ``("teacher", "uncertainty")`` on every row.
        learner: a module writing ``("learner", "action")`` and ``("learner", "uncertainty")``.
        k: the safety coefficient of ``f(U) = 1 - tanh(k U)``.
        on_impossible: when ``alpha_T + alpha_L <= eps``: ``"teacher"`` acts (the always
            attentive expert; ``p_teacher`` is written as 1), ``"learner"`` acts (0), or
            ``"raise"`` a ``RuntimeError``.
        explorer: an optional module writing ``("explorer", "action")``; enables UA-RS.
        explore_weight: ``w`` of UA-RS: ``"chosen"`` = the probability of the chosen component
            (the authors' code) or ``"confidence"`` = its alpha (the paper's Alg. 4 wording).
            Note: with a binary teacher (``U_T`` in ``{0, inf}``) ``"chosen"`` never explores:
            an attending teacher has ``alpha_T = 1`` so ``E'`` is the teacher, and an absent one
            has ``p_T = 0`` so the learner is kept with ``w = 1``. ``"confidence"`` explores
            where the teacher is absent and the learner is not fully confident.
            Yet ``upms`` is not ``upms-ne`` then: with an attending teacher UA-RPM picks the
            learner with ``q = alpha_L / (1 + alpha_L)`` and UA-RS keeps it with ``w = q``
            again (else ``E'``, the teacher), so the learner drives with ``q^2`` against
            ``upms-ne``'s ``q`` (``k = 30``, ``U_L = 0.01``: ``q = 0.415``, ``q^2 = 0.172``);
            with an absent teacher both let the learner drive. Table I's ``upms`` and
            ``upms-ne`` rows differ by that, not by exploration.
        query: ``"attentive"``, ``"acting"`` or ``"every"`` (every row queries: the paper's
            label-every-step wording).
        teacher_first_episode: the teacher acts and labels everywhere in episode 0 (see
            :meth:`~torchrl_upms.mixing.base.MixPolicyBase.set_episode`); an int ``N``: in
            the first ``N`` episodes.
        eps: the impossibility threshold on ``alpha_T + alpha_L``.
        handback: ``"sample"`` (the paper's rule: every step is drawn afresh, so an attending
            teacher hands control back with probability ``alpha_L / (alpha_T + alpha_L)`` per
            step) or ``"sticky"``: a teacher that drove the last step keeps control while its
            gate holds (:meth:`gate_holds`) or, with ``release``, while
            ``U_L`` stays above ``release`` (a hysteresis, as LazyDAgger's ``beta_r``); it
            reads ``("teacher", "in_control")`` (``with_teacher_state(env)``). A late teacher
            is then not handed back a drifting robot every other step.
        release: the learner's uncertainty above which a sticky teacher keeps control after
            its gate released (None: the gate alone).
        action_spec: the spec of ``"action"``, for :attr:`spec`; defaults to the learner's.
        validate: check the uncertainties (shape, NaN, sign) on every call.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_upms import keys
        >>> teacher = TensorDictModule(
        ...     lambda obs: (-obs, torch.zeros(*obs.shape[:-1], 1)),
        ...     in_keys=["observation"], out_keys=[keys.TEACHER_ACTION, keys.TEACHER_UNCERTAINTY])
        >>> learner = TensorDictModule(
        ...     lambda obs: (obs, torch.full((*obs.shape[:-1], 1), float("inf"))),
        ...     in_keys=["observation"], out_keys=[keys.LEARNER_ACTION, keys.LEARNER_UNCERTAINTY])
        >>> policy = RationalMixPolicy(teacher, learner)
        >>> td = policy(TensorDict({"observation": torch.ones(4, 2)}, [4]))
        >>> td["mix", "source"].squeeze(-1)  # only the teacher is confident
        tensor([0, 0, 0, 0])
        >>> td["action"][0]
        tensor([-1., -1.])
    """

    def __init__(
        self,
        teacher: TensorDictModuleBase | LazyTeacher,
        learner: TensorDictModuleBase,
        *,
        k: float = DEFAULT_K,
        on_impossible: Literal["teacher", "learner", "raise"] = "teacher",
        explorer: TensorDictModuleBase | None = None,
        explore_weight: Literal["chosen", "confidence"] = "chosen",
        query: Literal["attentive", "acting", "every"] = "attentive",
        teacher_first_episode: bool | int = False,
        eps: float = DEFAULT_EPS,
        handback: Literal["sample", "sticky"] = "sample",
        release: float | None = None,
        action_spec: TensorSpec | None = None,
        validate: bool = True,
    ) -> None:
        if handback not in HANDBACKS:
            raise ValueError(f"handback={handback!r} is not one of {HANDBACKS}.")
        if release is not None:
            if handback != "sticky":
                raise ValueError("release is the sticky handback's level: give handback='sticky'.")
            check_values(torch.as_tensor(float(release)), "release")
        if on_impossible not in ON_IMPOSSIBLE:
            raise ValueError(f"on_impossible={on_impossible!r} is not one of {ON_IMPOSSIBLE}.")
        if explore_weight not in EXPLORE_WEIGHTS:
            raise ValueError(f"explore_weight={explore_weight!r} is not one of {EXPLORE_WEIGHTS}.")
        k, eps = check_k(k), check_eps(eps)
        super().__init__(
            teacher,
            learner,
            explorer=explorer,
            query=query,
            teacher_first_episode=teacher_first_episode,
            action_spec=action_spec,
            validate=validate,
        )
        self.k = float(k)
        self.on_impossible = on_impossible
        self.explore_weight = explore_weight
        self.eps = float(eps)
        self.handback = handback
        self.release = None if release is None else float(release)

    def gate_holds(self, tensordict: TensorDictBase, u_t: torch.Tensor) -> torch.Tensor:
        """Where the teacher's own gate holds: a finite ``U_T`` and, for a teacher with a
        ``gate()`` (:class:`~torchrl_upms.contracts.TakeoverTeacher`), the gate without its
        sticky hold, as HG-DAgger's takeover reads it (a sticky teacher attends for as long as
        it is in control, so its ``U_T`` alone would never release)."""
        holds = torch.isfinite(u_t)
        if isinstance(self.teacher, TakeoverTeacher):
            holds = holds & self.teacher.gate(tensordict).reshape(u_t.shape).to(holds.device)
        return holds

    def held(self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor):
        """The rows a sticky teacher keeps: it drove the last step and its gate holds, or
        ``U_L > release``."""
        keep = self.gate_holds(tensordict, u_t)
        if self.release is not None:
            keep = keep | (u_l > self.release)
        return in_control(tensordict, f"{type(self).__name__}(handback='sticky')") & keep

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        alpha_t, alpha_l, p_teacher, impossible = rational_weights(
            u_t,
            u_l,
            self.k,
            self.eps,
            validate=False,  # forward() checked them
        )
        deterministic = is_deterministic()
        if deterministic:
            teacher_acts = alpha_t >= alpha_l
        else:
            teacher_acts = torch.rand_like(p_teacher) < p_teacher
        if bool(impossible.any()):
            if self.on_impossible == "raise":
                raise RuntimeError(
                    f"Impossible mixing in {int(impossible.sum())} of {impossible.numel()} rows: "
                    f"alpha_teacher + alpha_learner <= eps={self.eps} (both uncertain; "
                    f"on_impossible='raise')."
                )
            fallback = self.on_impossible == "teacher"
            teacher_acts = torch.where(impossible, fallback, teacher_acts)
            p_teacher = torch.where(impossible, float(fallback), p_teacher)
        held = None
        if self.handback == "sticky":  # the teacher in control keeps it (no draw)
            held = self.held(tensordict, u_t, u_l)
            teacher_acts = teacher_acts | held
            p_teacher = torch.where(held, 1.0, p_teacher)
        source = pick(teacher_acts)
        if self.explorer is not None and not deterministic:
            source = self._rational_sampling(source, teacher_acts, p_teacher, alpha_t, alpha_l)
            if held is not None:
                source = torch.where(held, keys.SOURCE_TEACHER, source)
        return Decision(source, p_teacher, alpha_t, alpha_l, impossible)

    def _rational_sampling(
        self,
        source: torch.Tensor,
        teacher_acts: torch.Tensor,
        p_teacher: torch.Tensor,
        alpha_t: torch.Tensor,
        alpha_l: torch.Tensor,
    ) -> torch.Tensor:
        """UA-RS: keep the chosen source with prob ``w``, else ``E'`` (T w.p. alpha_T, else E)."""
        if self.explore_weight == "chosen":
            w = torch.where(teacher_acts, p_teacher, 1.0 - p_teacher)
        else:
            w = torch.where(teacher_acts, alpha_t, alpha_l)
        draws = torch.rand((2, *source.shape), device=source.device)
        keep = draws[0] < w
        fallback = torch.where(draws[1] < alpha_t, keys.SOURCE_TEACHER, keys.SOURCE_EXPLORER)
        return torch.where(keep, source, fallback)
