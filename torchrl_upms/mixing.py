"""Uncertainty-aware rational policy mixing (UA-RPM) and sampling (UA-RS).

Each step and each env, the teacher ``T`` and the learner ``L`` report uncertainties
``U_T, U_L >= 0``. Their confidences are ``alpha = f(U) = 1 - tanh(k * U)`` and the teacher
acts with probability ``p_T = alpha_T / (alpha_T + alpha_L)``. When neither is confident
(``alpha_T + alpha_L <= eps``) the case is *impossible* and a designer's rule decides. With an
explorer, UA-RS then keeps the chosen component with probability ``w`` and otherwise hands
control to ``E'``: the teacher with probability ``alpha_T``, else the explorer.
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Binary, Bounded, Categorical, Composite, TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_upms import keys
from torchrl_upms.teachers import LazyTeacher

ON_IMPOSSIBLE = ("teacher", "learner", "raise")
EXPLORE_WEIGHTS = ("chosen", "confidence")
QUERY_RULES = ("attentive", "acting")


def confidence(u: torch.Tensor, k: float = 30.0) -> torch.Tensor:
    """The confidence ``f(U) = 1 - tanh(k * U)`` of an uncertainty ``U >= 0``.

    Computed as ``2 * sigmoid(-2 k U)``, which equals ``1 - tanh(k U)`` but keeps full
    relative precision for large ``U`` (so ratios of small confidences stay exact), and gives
    ``f(0) = 1`` and ``f(inf) = 0``.

    Args:
        u: uncertainties, any shape, ``>= 0`` (``inf`` allowed).
        k: the safety coefficient (saturation / threshold; 30 in the paper).

    Examples:
        >>> confidence(torch.tensor([0.0, 0.01, float("inf")]))
        tensor([1.0000, 0.7087, 0.0000])
    """
    u = torch.as_tensor(u)
    if not u.is_floating_point():
        u = u.float()
    return 2.0 * torch.sigmoid(-2.0 * k * u)


def rational_weights(
    u_teacher: torch.Tensor,
    u_learner: torch.Tensor,
    k: float = 30.0,
    eps: float = 1e-6,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """UA-RPM weights, elementwise over any (broadcastable) batch shape.

    Args:
        u_teacher: the teacher's uncertainty ``U_T >= 0``.
        u_learner: the learner's uncertainty ``U_L >= 0``.
        k: the safety coefficient.
        eps: ``alpha_T + alpha_L <= eps`` is *impossible*.

    Returns:
        ``(alpha_teacher, alpha_learner, p_teacher, impossible)``. ``p_teacher =
        alpha_T / (alpha_T + alpha_L)`` where possible (so ``p_teacher + p_learner = 1``);
        where impossible it is 0.5 (no information) and the caller's rule decides.

    Examples:
        >>> a_t, a_l, p_t, imp = rational_weights(
        ...     torch.tensor([0.0, 0.0, float("inf")]), torch.tensor([0.0, float("inf"), 0.0])
        ... )
        >>> p_t
        tensor([0.5000, 1.0000, 0.0000])
        >>> rational_weights(torch.tensor(float("inf")), torch.tensor(float("inf")))[3]
        tensor(True)
    """
    alpha_t = confidence(u_teacher, k)
    alpha_l = confidence(u_learner, k)
    alpha_t, alpha_l = torch.broadcast_tensors(alpha_t, alpha_l)
    total = alpha_t + alpha_l
    impossible = total <= eps
    p_teacher = torch.where(
        impossible,
        torch.full_like(total, 0.5),
        alpha_t / total.clamp_min(torch.finfo(total.dtype).tiny),
    )
    return alpha_t, alpha_l, p_teacher, impossible


def check_uncertainty(tensordict: TensorDictBase, key: NestedKey) -> torch.Tensor:
    """Reads an uncertainty and checks it is ``[*B, 1]``, not NaN and not negative.

    Raises:
        KeyError: the key is missing (named).
        ValueError: wrong shape (both shapes given), NaN or negative values (key named).
    """
    u = tensordict.get(key, None)
    if u is None:
        raise KeyError(
            f"RationalMixPolicy needs {key!r} in the tensordict, but it is missing "
            f"(present: {sorted(map(str, tensordict.keys(True, True)))})."
        )
    expected = (*tensordict.batch_size, 1)
    if tuple(u.shape) != expected:
        raise ValueError(
            f"{key!r} must have shape [*batch, 1] = {list(expected)}, got {list(u.shape)}."
        )
    if not bool((u >= 0).all()):
        if bool(torch.isnan(u).any()):
            raise ValueError(f"{key!r} contains NaN; uncertainties must be >= 0 (inf allowed).")
        raise ValueError(
            f"{key!r} contains negative values (min {u.min().item():.4g}); uncertainties must "
            "be >= 0."
        )
    return u


def _is_deterministic() -> bool:
    etype = exploration_type()
    return etype is not None and etype != ExplorationType.RANDOM


def _scatter_rows(
    step,
    in_keys: list[NestedKey] | None,
    tensordict: TensorDictBase,
    mask: torch.Tensor,
    key: NestedKey,
    out: torch.Tensor,
) -> None:
    """Runs ``step`` on the masked rows only and writes its ``key`` into ``out[mask]``.

    Only ``in_keys`` (unless None) are indexed, so large unrelated entries are not copied.
    """
    if not bool(mask.any()):
        return
    if in_keys is not None:
        tensordict = tensordict.select(*in_keys, strict=False)
    rows = step(tensordict[mask])
    out[mask] = rows.get(key).to(out.dtype).reshape(out[mask].shape)


class RationalMixPolicy(TensorDictModuleBase):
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
    :func:`~torchrl_upms.teachers.teacher_state_primer` carries to the next step for sticky
    teachers.

    Args:
        teacher: a :class:`~torchrl_upms.teachers.TeacherBase` (lazy: its ``action_step`` runs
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
        query: ``"attentive"`` or ``"acting"``, see above.
        eps: the impossibility threshold on ``alpha_T + alpha_L``.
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
        k: float = 30.0,
        on_impossible: Literal["teacher", "learner", "raise"] = "teacher",
        explorer: TensorDictModuleBase | None = None,
        explore_weight: Literal["chosen", "confidence"] = "chosen",
        query: Literal["attentive", "acting"] = "attentive",
        eps: float = 1e-6,
        action_spec: TensorSpec | None = None,
        validate: bool = True,
    ) -> None:
        super().__init__()
        if on_impossible not in ON_IMPOSSIBLE:
            raise ValueError(f"on_impossible={on_impossible!r} is not one of {ON_IMPOSSIBLE}.")
        if explore_weight not in EXPLORE_WEIGHTS:
            raise ValueError(f"explore_weight={explore_weight!r} is not one of {EXPLORE_WEIGHTS}.")
        if query not in QUERY_RULES:
            raise ValueError(f"query={query!r} is not one of {QUERY_RULES}.")
        if not k > 0:
            raise ValueError(f"k must be > 0, got {k!r}.")
        self.teacher = teacher
        self.learner = learner
        self.explorer = explorer
        self.k = float(k)
        self.on_impossible = on_impossible
        self.explore_weight = explore_weight
        self.query = query
        self.eps = float(eps)
        self.validate = validate
        self.lazy_teacher = isinstance(teacher, LazyTeacher)

        in_keys: list[NestedKey] = []
        for module in (teacher, learner, explorer):
            for key in getattr(module, "in_keys", []):
                if key not in in_keys and key not in self._produced_keys():
                    in_keys.append(key)
        self.in_keys = in_keys
        self.out_keys = [
            keys.TEACHER_UNCERTAINTY,
            keys.TEACHER_ACTION,
            keys.TEACHER_QUERIED,
            keys.LEARNER_ACTION,
            keys.LEARNER_UNCERTAINTY,
            *[k_ for k_ in getattr(learner, "out_keys", []) if k_ not in self._produced_keys()],
            keys.MIX_ALPHA_TEACHER,
            keys.MIX_ALPHA_LEARNER,
            keys.MIX_P_TEACHER,
            keys.MIX_SOURCE,
            keys.MIX_IMPOSSIBLE,
            keys.ACTION,
            keys.next_key(keys.TEACHER_IN_CONTROL),
        ]
        self._spec = self._make_spec(action_spec)

    @staticmethod
    def _produced_keys() -> tuple[NestedKey, ...]:
        return (
            keys.TEACHER_UNCERTAINTY,
            keys.TEACHER_ACTION,
            keys.LEARNER_ACTION,
            keys.LEARNER_UNCERTAINTY,
        )

    def _make_spec(self, action_spec: TensorSpec | None) -> Composite:
        if action_spec is None:
            learner_spec = getattr(self.learner, "spec", None)
            if isinstance(learner_spec, Composite):
                for key in (keys.ACTION, keys.LEARNER_ACTION):
                    if action_spec is None and key in learner_spec.keys(True, True):
                        action_spec = learner_spec[key]
            elif isinstance(learner_spec, TensorSpec):
                action_spec = learner_spec
        unit = Bounded(0.0, 1.0, shape=(1,), dtype=torch.float32)
        spec = Composite(
            {
                keys.MIX_ALPHA_TEACHER: unit.clone(),
                keys.MIX_ALPHA_LEARNER: unit.clone(),
                keys.MIX_P_TEACHER: unit.clone(),
                keys.MIX_SOURCE: Categorical(3, shape=(1,), dtype=torch.int64),
                keys.MIX_IMPOSSIBLE: Binary(n=1, shape=(1,), dtype=torch.bool),
                keys.TEACHER_QUERIED: Binary(n=1, shape=(1,), dtype=torch.bool),
            }
        )
        if action_spec is not None:
            spec[keys.ACTION] = action_spec.clone()
        return spec

    @property
    def spec(self) -> Composite:
        """Specs of ``"action"`` (when known) and of the mixing keys, unbatched."""
        return self._spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch = tensordict.batch_size
        if self.lazy_teacher:
            self.teacher.uncertainty_step(tensordict)
        else:
            self.teacher(tensordict)
        self.learner(tensordict)
        if self.validate:
            u_t = check_uncertainty(tensordict, keys.TEACHER_UNCERTAINTY)
            u_l = check_uncertainty(tensordict, keys.LEARNER_UNCERTAINTY)
        else:
            u_t = tensordict.get(keys.TEACHER_UNCERTAINTY)
            u_l = tensordict.get(keys.LEARNER_UNCERTAINTY)
        learner_action = tensordict.get(keys.LEARNER_ACTION, None)
        if learner_action is None:
            raise KeyError(f"The learner did not write {keys.LEARNER_ACTION!r}.")

        alpha_t, alpha_l, p_teacher, impossible = rational_weights(u_t, u_l, self.k, self.eps)
        deterministic = _is_deterministic()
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

        source = torch.where(teacher_acts, keys.SOURCE_TEACHER, keys.SOURCE_LEARNER)
        if self.explorer is not None and not deterministic:
            source = self._rational_sampling(source, teacher_acts, p_teacher, alpha_t, alpha_l)

        teacher_acts = source == keys.SOURCE_TEACHER
        queried = teacher_acts
        if self.query == "attentive":
            queried = queried | torch.isfinite(u_t)
        teacher_action = self._teacher_action(tensordict, queried, learner_action)

        action = torch.where(teacher_acts, teacher_action, learner_action)
        explores = source == keys.SOURCE_EXPLORER
        if self.explorer is not None and bool(explores.any()):
            explorer_action = torch.zeros_like(learner_action)
            _scatter_rows(
                self.explorer,
                list(self.explorer.in_keys),
                tensordict,
                explores.reshape(batch),
                keys.EXPLORER_ACTION,
                explorer_action,
            )
            action = torch.where(explores, explorer_action, action)

        tensordict.set(keys.TEACHER_ACTION, teacher_action)
        tensordict.set(keys.TEACHER_QUERIED, queried)
        tensordict.set(keys.MIX_ALPHA_TEACHER, alpha_t)
        tensordict.set(keys.MIX_ALPHA_LEARNER, alpha_l)
        tensordict.set(keys.MIX_P_TEACHER, p_teacher)
        tensordict.set(keys.MIX_SOURCE, source)
        tensordict.set(keys.MIX_IMPOSSIBLE, impossible)
        tensordict.set(keys.ACTION, action)
        tensordict.set(keys.next_key(keys.TEACHER_IN_CONTROL), teacher_acts)
        return tensordict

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

    def _teacher_action(
        self, tensordict: TensorDictBase, queried: torch.Tensor, like: torch.Tensor
    ) -> torch.Tensor:
        """The teacher's action on queried rows (asked only there if lazy), zeros elsewhere."""
        if self.lazy_teacher:
            action = torch.zeros_like(like)
            _scatter_rows(
                self.teacher.action_step,
                getattr(self.teacher, "action_in_keys", None),
                tensordict,
                queried.reshape(tensordict.batch_size),
                keys.TEACHER_ACTION,
                action,
            )
            return action
        action = tensordict.get(keys.TEACHER_ACTION, None)
        if action is None:
            raise KeyError(f"The teacher did not write {keys.TEACHER_ACTION!r}.")
        action = action.to(like.dtype).reshape(like.shape)
        return torch.where(queried, action, torch.zeros_like(action))
