"""MixPolicyBase: the mechanics every teacher/learner mixing rule shares.

A mixing policy runs the teacher's uncertainty step and the learner, lets its rule
(:meth:`MixPolicyBase.decide`) pick a source per row (0 teacher, 1 learner, 2 explorer), asks
the teacher for an action only on the rows that need one, runs the explorer only where it
acts, and writes the executed ``"action"`` with every ``("mix", ...)`` key on every call.
:class:`~torchrl_upms.mixing.upms.RationalMixPolicy` (UPMS) and the baselines of
:mod:`torchrl_upms.mixing.baselines` differ only in their rule.
"""

from __future__ import annotations

import contextlib
import math
import numbers
from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Binary, Bounded, Categorical, Composite, TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_upms import keys
from torchrl_upms.contracts import LazyTeacher
from torchrl_upms.mixing.query import TeacherQuery, select_rows

QUERY_RULES = ("attentive", "acting", "every")
DEFAULT_K = 30.0  # the paper's safety coefficient
# What the mixing policy itself writes or reads from its teacher and learner.
PRODUCED = (
    keys.TEACHER_UNCERTAINTY,
    keys.TEACHER_ACTION,
    keys.LEARNER_ACTION,
    keys.LEARNER_UNCERTAINTY,
)
MIX_KEYS = (
    keys.MIX_ALPHA_TEACHER,
    keys.MIX_ALPHA_LEARNER,
    keys.MIX_P_TEACHER,
    keys.MIX_SOURCE,
    keys.MIX_IMPOSSIBLE,
)


@dataclass
class Decision:
    """What a rule decided for each row (all ``[*B, 1]``)."""

    source: torch.Tensor  # int64: 0 teacher, 1 learner, 2 explorer
    p_teacher: torch.Tensor  # the probability the teacher acts under this rule
    alpha_teacher: torch.Tensor
    alpha_learner: torch.Tensor
    impossible: torch.Tensor  # bool


def check_k(k: float) -> float:
    """``k`` as a float, or a ``ValueError``: it must be a number > 0 (``inf``: a hard gate)."""
    if isinstance(k, bool) or not isinstance(k, numbers.Real) or not k > 0:  # NaN fails too
        raise ValueError(f"k must be a number > 0 (inf: a hard 0 / 1 gate), got {k!r}.")
    return float(k)


def check_values(u: torch.Tensor, name: str = "the uncertainty") -> None:
    """Raises a ``ValueError`` naming ``name`` if ``u`` holds NaN or negative values."""
    if not bool((u >= 0).all()):
        if bool(torch.isnan(u).any()):
            raise ValueError(f"{name} contains NaN; uncertainties must be >= 0 (inf allowed).")
        raise ValueError(
            f"{name} contains negative values (min {u.min().item():.4g}); uncertainties must "
            "be >= 0."
        )


def confidence(u: torch.Tensor, k: float = DEFAULT_K, *, validate: bool = True) -> torch.Tensor:
    """The confidence ``f(U) = 1 - tanh(k * U)`` of an uncertainty ``U >= 0``.

    Computed as ``2 * sigmoid(-2 k U)``, which equals ``1 - tanh(k U)`` but keeps full
    relative precision for large ``U`` (so ratios of small confidences stay exact), and gives
    ``f(0) = 1`` and ``f(inf) = 0``. ``k = inf`` is the hard gate ``f(0) = 1``, else 0.

    Args:
        u: uncertainties, any shape, ``>= 0`` (``inf`` allowed).
        k: the safety coefficient (saturation / threshold; 30 in the paper), ``> 0``.
        validate: check ``u`` (NaN or negative values raise); callers that checked it already
            pass False.

    Raises:
        ValueError: ``k`` is not > 0, or ``u`` holds NaN or negative values.

    Examples:
        >>> confidence(torch.tensor([0.0, 0.01, float("inf")]))
        tensor([1.0000, 0.7087, 0.0000])
        >>> confidence(torch.tensor([0.0, 1e-9]), k=float("inf"))
        tensor([1., 0.])
        >>> confidence(torch.tensor([-0.5]))
        Traceback (most recent call last):
        ...
        ValueError: the uncertainty contains negative values (min -0.5); uncertainties must be >= 0.
    """
    k = check_k(k)
    u = torch.as_tensor(u)
    if not u.is_floating_point():
        u = u.float()
    if validate:
        check_values(u)
    scaled = u * k
    if k == math.inf:  # inf * 0 is NaN: U = 0 is full confidence at any k
        scaled = torch.where(u == 0, torch.zeros_like(u), scaled)
    return 2.0 * torch.sigmoid(-2.0 * scaled)


def check_uncertainty(tensordict: TensorDictBase, key: NestedKey) -> torch.Tensor:
    """Reads an uncertainty and checks it is ``[*B, 1]``, not NaN and not negative.

    Raises:
        KeyError: the key is missing (named).
        ValueError: wrong shape (both shapes given), NaN or negative values (key named).
    """
    u = tensordict.get(key, None)
    if u is None:
        raise KeyError(
            f"The mixing policy needs {key!r} in the tensordict, but it is missing "
            f"(present: {sorted(map(str, tensordict.keys(True, True)))})."
        )
    expected = (*tensordict.batch_size, 1)
    if tuple(u.shape) != expected:
        raise ValueError(
            f"{key!r} must have shape [*batch, 1] = {list(expected)}, got {list(u.shape)}."
        )
    check_values(u, repr(key))
    return u


ACTION_KEYS = {
    keys.SOURCE_TEACHER: keys.TEACHER_ACTION,
    keys.SOURCE_LEARNER: keys.LEARNER_ACTION,
    keys.SOURCE_EXPLORER: keys.EXPLORER_ACTION,
}


def check_action(action: torch.Tensor, source: torch.Tensor) -> None:
    """Raises a ``ValueError`` naming the key and rows if an action to execute is NaN."""
    bad = torch.isnan(action).reshape(*source.shape[:-1], -1).any(-1)
    if bool(bad.any()):
        rows = bad.reshape(-1).nonzero().flatten()
        who = int(source.reshape(-1)[rows[0]])
        raise ValueError(
            f"The action to execute is NaN on {len(rows)} rows (first: flat row "
            f"{int(rows[0])}), where it comes from {ACTION_KEYS[who]!r}: the "
            f"{('teacher', 'learner', 'explorer')[who]} gave NaN."
        )


@contextlib.contextmanager
def named_batch_errors(role: str, module, batch: torch.Size):
    """Turns tensordict's bare "batch dimension mismatch" inside ``module`` into an error that
    names the module and the batch it was given."""
    try:
        yield
    except RuntimeError as err:
        if "batch dimension mismatch" not in str(err):
            raise
        raise ValueError(
            f"The {role} ({type(module).__name__}) wrote a value whose leading dimensions are "
            f"not the batch {list(batch)}: {err}"
        ) from err


def is_deterministic() -> bool:
    """True under a non-random exploration type (DETERMINISTIC, MODE, MEAN, MEDIAN)."""
    etype = exploration_type()
    return etype is not None and etype != ExplorationType.RANDOM


def mix_spec(action_spec: TensorSpec | None) -> Composite:
    """The unbatched spec of the mixing keys (and of ``"action"`` when known)."""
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


def learner_action_spec(learner: TensorDictModuleBase) -> TensorSpec | None:
    """The learner's action spec, if its ``spec`` tells one."""
    spec = getattr(learner, "spec", None)
    if isinstance(spec, Composite):
        for key in (keys.ACTION, keys.LEARNER_ACTION):
            if key in spec.keys(True, True):
                return spec[key]
        return None
    return spec if isinstance(spec, TensorSpec) else None


def teacher_only(u_t: torch.Tensor) -> Decision:
    """The teacher acts on every row (the protocol's first episode)."""
    ones = torch.ones_like(u_t)
    source = torch.full(u_t.shape, keys.SOURCE_TEACHER, dtype=torch.int64, device=u_t.device)
    zeros = torch.zeros_like(u_t, dtype=torch.bool)
    return Decision(source, ones, ones, torch.zeros_like(u_t), zeros)


class MixPolicyBase(TensorDictModuleBase):
    """Shared mechanics of the mixing policies; subclasses implement :meth:`decide`.

    Args:
        teacher: a :class:`~torchrl_upms.contracts.LazyTeacher` (its ``action_step`` runs
            only on the rows that need it) or any module writing ``("teacher", "action")`` and
            ``("teacher", "uncertainty")`` on every row.
        learner: a module writing ``("learner", "action")`` and ``("learner", "uncertainty")``.
        explorer: an optional module writing ``("explorer", "action")``.
        query: which rows query the teacher beyond those where it acts: ``"acting"`` (none),
            ``"attentive"`` (finite ``U_T``: an attentive teacher labels), ``"every"`` (all).
        teacher_first_episode: in episode 0 (see :meth:`set_episode`) the teacher acts and
            labels everywhere (the paper's protocol: the algorithm registry turns it on).
        action_spec: the spec of ``"action"`` for :attr:`spec`; defaults to the learner's.
        validate: check the uncertainties (shape, NaN, sign) on every call.
    """

    def __init__(
        self,
        teacher: TensorDictModuleBase | LazyTeacher,
        learner: TensorDictModuleBase,
        *,
        explorer: TensorDictModuleBase | None = None,
        query: Literal["attentive", "acting", "every"] = "acting",
        teacher_first_episode: bool = False,
        action_spec: TensorSpec | None = None,
        validate: bool = True,
    ) -> None:
        super().__init__()
        if query not in QUERY_RULES:
            raise ValueError(f"query={query!r} is not one of {QUERY_RULES}.")
        self.teacher, self.learner, self.explorer = teacher, learner, explorer
        self.query = query
        self.teacher_first_episode = teacher_first_episode
        self.validate = validate
        self.lazy_teacher = isinstance(teacher, LazyTeacher)
        self.episode, self.horizon, self.teacher_only = 0, None, False
        # (episode, horizon or -1, generation): a buffer, so that TorchRL's weight sync carries
        # the schedule to policy copies in process or Ray workers (see set_episode).
        self.register_buffer("schedule", torch.tensor([0, -1, 0], dtype=torch.int64))
        self._schedule_seen = (0, -1, 0)
        in_keys: list[NestedKey] = []
        for module in (teacher, learner, explorer):
            for key in getattr(module, "in_keys", []):
                if key not in in_keys and key not in PRODUCED:
                    in_keys.append(key)
        self.in_keys = in_keys
        extra = [k for k in getattr(learner, "out_keys", []) if k not in PRODUCED]
        self.out_keys = [
            keys.TEACHER_UNCERTAINTY,
            keys.TEACHER_ACTION,
            keys.TEACHER_QUERIED,
            keys.LEARNER_ACTION,
            keys.LEARNER_UNCERTAINTY,
            *extra,
            *MIX_KEYS,
            keys.ACTION,
            keys.next_key(keys.TEACHER_IN_CONTROL),
        ]
        self._spec = mix_spec(action_spec or learner_action_spec(learner))

    @property
    def spec(self) -> Composite:
        """Specs of ``"action"`` (when known) and of the mixing keys, unbatched."""
        return self._spec

    # -------------------------------------------------------------- schedule
    def set_episode(self, episode: int, horizon: int | None = None) -> None:
        """Tells the policy a new episode starts (its schedule may depend on it).

        The episode is written into the ``schedule`` buffer (with a generation counter), and
        every :meth:`forward` compares it with the last one it saw: a copy of this policy in
        another process picks the new episode up from its first call after a weight update
        (``collector.update_policy_weights_()``), with no other channel.
        """
        generation = int(self.schedule[2]) + 1
        value = [int(episode), -1 if horizon is None else int(horizon), generation]
        self.schedule.copy_(torch.tensor(value, dtype=torch.int64))
        self._sync_schedule()

    def _sync_schedule(self) -> None:
        seen = tuple(self.schedule.tolist())
        if seen == self._schedule_seen:
            return
        self._schedule_seen = seen
        episode, horizon, _ = seen
        self.episode = episode
        self.horizon = None if horizon < 0 else horizon
        self.teacher_only = self.teacher_first_episode and self.episode == 0
        self.on_episode_start()

    def on_episode_start(self) -> None:
        """Hook: per-episode state of a rule (e.g. DAgger's beta)."""

    def executed(self, action: torch.Tensor, teacher_acts: torch.Tensor) -> torch.Tensor:
        """Hook: the action to execute from the chosen one (LazyDAgger adds noise to the
        teacher's); the label keeps the teacher's own action. The identity by default."""
        return action

    # ------------------------------------------------------------------ rule
    def decide(
        self,
        tensordict: TensorDictBase,
        u_t: torch.Tensor,
        u_l: torch.Tensor,
        query: TeacherQuery,
    ) -> Decision:
        """Picks the source of every row. Subclasses implement it.

        ``query(mask)`` returns the teacher's actions, asking it on the ``mask`` rows (a rule
        that needs them to decide, as EnsembleDAgger; the rows asked count as queried).
        """
        raise NotImplementedError

    # --------------------------------------------------------------- forward
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._sync_schedule()
        batch = tensordict.batch_size
        with named_batch_errors("teacher", self.teacher, batch):
            if self.lazy_teacher:
                self.teacher.uncertainty_step(tensordict)
            else:
                self.teacher(tensordict)
        with named_batch_errors("learner", self.learner, batch):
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
        if self.validate and tuple(learner_action.shape[: len(batch)]) != tuple(batch):
            raise ValueError(
                f"{keys.LEARNER_ACTION!r} has shape {list(learner_action.shape)}; the batch is "
                f"{list(batch)}, so it must be [{', '.join(map(str, batch))}, action_dim]."
            )
        query = TeacherQuery(self.teacher, tensordict, like=learner_action)
        if self.teacher_only:
            decision, wanted = teacher_only(u_t), torch.ones_like(u_t, dtype=torch.bool)
        else:
            decision, wanted = self.decide(tensordict, u_t, u_l, query), self._wanted(u_t)
        source = decision.source
        teacher_acts = source == keys.SOURCE_TEACHER
        teacher_action = query((teacher_acts | wanted).reshape(batch))
        action = self.executed(
            torch.where(teacher_acts, teacher_action, learner_action), teacher_acts
        )
        explores = source == keys.SOURCE_EXPLORER
        if bool(explores.any()):
            action = torch.where(explores, self._explore(tensordict, explores, action), action)
        if self.validate:
            check_action(action, source)
        tensordict.set(keys.TEACHER_ACTION, teacher_action.clone())
        tensordict.set(keys.TEACHER_QUERIED, query.asked.reshape(*batch, 1).clone())
        tensordict.set(keys.MIX_ALPHA_TEACHER, decision.alpha_teacher)
        tensordict.set(keys.MIX_ALPHA_LEARNER, decision.alpha_learner)
        tensordict.set(keys.MIX_P_TEACHER, decision.p_teacher)
        tensordict.set(keys.MIX_SOURCE, source)
        tensordict.set(keys.MIX_IMPOSSIBLE, decision.impossible)
        tensordict.set(keys.ACTION, action)
        tensordict.set(keys.next_key(keys.TEACHER_IN_CONTROL), teacher_acts)
        return tensordict

    def _explore(self, tensordict, explores: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """The explorer's actions on the ``explores`` rows (zeros elsewhere)."""
        if self.explorer is None:
            raise RuntimeError(f"{type(self).__name__} chose the explorer but has none.")
        mask = explores.reshape(tensordict.batch_size)
        out = torch.zeros_like(like)
        rows = select_rows(tensordict, list(self.explorer.in_keys), mask)
        values = self.explorer(rows).get(keys.EXPLORER_ACTION)
        out[mask] = values.to(out.dtype).reshape(out[mask].shape)
        return out

    def _wanted(self, u_t: torch.Tensor) -> torch.Tensor:
        """The rows whose label the query rule asks for, besides the teacher's own."""
        if self.query == "every":
            return torch.ones_like(u_t, dtype=torch.bool)
        if self.query == "attentive":
            return torch.isfinite(u_t)
        return torch.zeros_like(u_t, dtype=torch.bool)
