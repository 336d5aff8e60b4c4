"""MixPolicyBase: the mechanics every teacher/learner mixing rule shares.

A mixing policy runs the teacher's uncertainty step and the learner (the learner first for a
teacher with ``reads_learner_action = True``, whose uncertainty reads the learner's action),
lets its rule (:meth:`MixPolicyBase.decide`) pick a source per row (0 teacher, 1 learner,
2 explorer), asks the teacher for an action only on the rows that need one, runs the explorer
only where it acts, and writes the executed ``"action"`` with every ``("mix", ...)`` key on
every call, and ``("next", "teacher", "in_control")``: the teacher acted and keeps control
(false after a rule's release step, ``Decision.hands_back``).
:class:`~torchrl_upms.mixing.upms.RationalMixPolicy` (UPMS) and the baselines of
:mod:`torchrl_upms.mixing.baselines` differ only in their rule.
"""

from __future__ import annotations

from typing import Any, Literal

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Binary, Bounded, Categorical, Composite, TensorSpec

from torchrl_upms import keys
from torchrl_upms.checks import check_int
from torchrl_upms.contracts import LazyTeacher
from torchrl_upms.mixing._shared import check_action, check_uncertainty, named_batch_errors
from torchrl_upms.mixing.decision import Decision
from torchrl_upms.mixing.query import TeacherQuery, explorer_actions
from torchrl_upms.modules.discrete_actions import DiscreteActions, is_discrete, row_mask, spec_text

QUERY_RULES = ("attentive", "acting", "every")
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


def policy_keys(teacher, learner, explorer) -> tuple[list[NestedKey], list[NestedKey]]:
    """A mixing policy's ``in_keys`` (what its parts read, less what they write for each other)
    and ``out_keys``."""
    in_keys: list[NestedKey] = []
    extra = [k for k in getattr(learner, "out_keys", []) if k not in PRODUCED]
    for module in (teacher, learner, explorer):
        for key in getattr(module, "in_keys", []):
            if key not in in_keys and key not in PRODUCED and key not in extra:
                in_keys.append(key)
    out_keys = [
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
    return in_keys, out_keys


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


def check_learner_fits(learner: TensorDictModuleBase, action_spec: TensorSpec | None) -> None:
    """A ``ValueError`` naming both specs where ``learner`` says what it writes (a ``discrete``
    attribute, as the library's learners have) and that does not fit ``action_spec``: a float
    head on a discrete spec, a categorical learner on a continuous one, another ``n`` or
    encoding."""
    if action_spec is None or not hasattr(learner, "discrete"):
        return
    own = learner.discrete
    key, name = keys.LEARNER_ACTION, type(learner).__name__
    if is_discrete(action_spec) and own is None:
        raise ValueError(
            f"The env's action spec is {spec_text(action_spec)}, but the learner ({name}) writes "
            f"float actions to {key!r} (its spec: {spec_text(learner_action_spec(learner))}): "
            "give it the env's spec, e.g. make_state_learner(obs_dim, "
            "action_spec=env.action_spec), for a logits head."
        )
    if own is None:
        return
    if not is_discrete(action_spec):
        raise ValueError(
            f"The learner ({name}) is categorical ({spec_text(own.spec)} for {key!r}), but the "
            f"env's action spec is {spec_text(action_spec)}: a continuous action needs a "
            "learner without a discrete action_spec."
        )
    env = DiscreteActions(action_spec)
    if (own.n, own.one_hot, own.shape, own.dtype) != (env.n, env.one_hot, env.shape, env.dtype):
        raise ValueError(
            f"The learner ({name}) writes {key!r} as {spec_text(own.spec)}, but the env's action "
            f"spec is {spec_text(action_spec)}: build the learner with action_spec=env.action_spec."
        )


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
            labels everywhere (the paper's protocol: the algorithm registry turns it on); an
            int ``N`` gives the first ``N`` episodes to the teacher (a longer warm start,
            ``TrainerConfig.teacher_episodes``).
        action_spec: the spec of ``"action"`` for :attr:`spec`; defaults to the learner's. A
            discrete spec (``Categorical``, ``OneHot``) makes every action an index or a one-hot
            vector in the spec's own encoding and dtype: a learner whose own spec disagrees is
            refused here, and (``validate``) the learner's and the teacher's actions are
            checked against it on every call, naming the key and the spec.
        validate: check the uncertainties (shape, NaN, sign) and the actions (shape, encoding)
            on every call.
    """

    def __init__(
        self,
        teacher: TensorDictModuleBase | LazyTeacher,
        learner: TensorDictModuleBase,
        *,
        explorer: TensorDictModuleBase | None = None,
        query: Literal["attentive", "acting", "every"] = "acting",
        teacher_first_episode: bool | int = False,
        action_spec: TensorSpec | None = None,
        validate: bool = True,
    ) -> None:
        super().__init__()
        if query not in QUERY_RULES:
            raise ValueError(f"query={query!r} is not one of {QUERY_RULES}.")
        self.teacher, self.learner, self.explorer = teacher, learner, explorer
        self.query = query
        if not isinstance(teacher_first_episode, bool):  # True / False, or N episodes
            check_int("teacher_first_episode", teacher_first_episode, 0)
        self.teacher_first_episode = teacher_first_episode
        self.validate = validate
        self.lazy_teacher = isinstance(teacher, LazyTeacher)
        self.episode, self.horizon, self.teacher_only = 0, None, False
        # (episode, horizon or -1, generation): a buffer, so that TorchRL's weight sync carries
        # the schedule to policy copies in process or Ray workers (see set_episode).
        self.register_buffer("schedule", torch.tensor([0, -1, 0], dtype=torch.int64))
        self._schedule_seen = (0, -1, 0)
        self.in_keys, self.out_keys = policy_keys(teacher, learner, explorer)
        self.action_spec = action_spec or learner_action_spec(learner)
        self._spec = mix_spec(self.action_spec)
        check_learner_fits(learner, self.action_spec)
        # A discrete action spec: its encoding (None: continuous actions).
        self.discrete = DiscreteActions.from_spec(self.action_spec)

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
        self.teacher_only = self.episode < int(self.teacher_first_episode)
        self.on_episode_start()

    def on_episode_start(self) -> None:
        """Hook: per-episode state of a rule (e.g. DAgger's beta)."""

    def executed(self, action: torch.Tensor, teacher_holds: torch.Tensor) -> torch.Tensor:
        """Hook: the action to execute from the chosen one (LazyDAgger adds noise to the
        teacher's where it ``teacher_holds`` control past this step; on a hand-back step, see
        ``Decision.hands_back``, the teacher's clean action runs); the label keeps the
        teacher's own action. The identity by default."""
        return action

    def weighed_uncertainty(self, tensordict: TensorDictBase, u_t: torch.Tensor) -> torch.Tensor:
        """Hook: the teacher's uncertainty the rule weighs, from the one it reported (the
        graded calibrated rule makes an absent teacher's ``inf`` finite). :meth:`forward`
        writes it to ``("teacher", "uncertainty")``; the query rule reads the reported one.
        The reported one by default."""
        return u_t

    def weighed_learner_uncertainty(
        self, tensordict: TensorDictBase, u_l: torch.Tensor
    ) -> torch.Tensor:
        """Hook: the learner's uncertainty the rule weighs, from the one it reported (the
        conformal rule weighs its calibrated interval instead). ``("learner", "uncertainty")``
        keeps the reported one. The reported one by default."""
        return u_l

    def advance(self, rule_state: Any) -> None:
        """Hook: keeps the rule's state for the next step (``Decision.rule_state``), once the
        step is taken. A rule whose decisions carry a state overrides it."""
        raise NotImplementedError(
            f"{type(self).__name__}.decide returned a rule_state, but {type(self).__name__} "
            "does not override advance() to keep it."
        )

    # ------------------------------------------------------------------ rule
    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        """Picks the source of every row. Subclasses implement it, free of side effects: it
        reads the policy and ``tensordict`` and changes neither (it may draw random numbers);
        a rule's per-episode state is set in :meth:`on_episode_start`, its per-step state goes
        back in ``Decision.rule_state`` (see :meth:`advance`).

        ``query(mask)`` returns the teacher's actions, asking it on the ``mask`` rows (a rule
        that needs them to decide, as EnsembleDAgger; the rows asked count as queried).
        """
        raise NotImplementedError

    # --------------------------------------------------------------- forward
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One step for every row: the teacher's uncertainty and the learner, then
        :meth:`decide`, the teacher asked only on the rows that need its action and the explorer
        where it acts; writes the executed ``"action"`` and the ``("mix", ...)`` and
        ``("teacher", ...)`` entries of :attr:`out_keys`."""
        self._sync_schedule()
        batch = tensordict.batch_size
        # A teacher whose uncertainty reads the learner's action of this step (a gate on it,
        # as MetaDrive's expert) says reads_learner_action: the learner runs first then.
        learner_first = bool(getattr(self.teacher, "reads_learner_action", False))
        if learner_first:
            self._run_learner(tensordict, batch)
        with named_batch_errors("teacher", self.teacher, batch):
            if self.lazy_teacher:
                self.teacher.uncertainty_step(tensordict)
            else:  # not lazy: a module
                self.teacher(tensordict)  # type: ignore[operator]
        if not learner_first:
            self._run_learner(tensordict, batch)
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
        if self.validate:
            self._check_learner_action(learner_action, batch)
        query = TeacherQuery(
            self.teacher,
            tensordict,
            like=learner_action,
            spec=self.action_spec if self.validate else None,
            discrete=self.discrete,
        )
        if self.teacher_only:
            decision = Decision.teacher_everywhere(u_t)
            wanted = torch.ones_like(u_t, dtype=torch.bool)
        else:
            weighed = self.weighed_uncertainty(tensordict, u_t)
            if weighed is not u_t:
                tensordict.set(keys.TEACHER_UNCERTAINTY, weighed)
            u_l = self.weighed_learner_uncertainty(tensordict, u_l)
            decision, wanted = self.decide(tensordict, weighed, u_l, query), self._wanted(u_t)
        source = decision.source
        teacher_acts = source == keys.SOURCE_TEACHER
        teacher_action = query((teacher_acts | wanted).reshape(batch))
        holds = teacher_acts if decision.hands_back is None else teacher_acts & ~decision.hands_back
        rows = row_mask(teacher_acts, batch, learner_action)  # [*B] for an index action
        action = self.executed(torch.where(rows, teacher_action, learner_action), holds)
        explores = source == keys.SOURCE_EXPLORER
        if bool(explores.any()):
            chosen = explorer_actions(self, tensordict, explores, like=action)
            action = torch.where(row_mask(explores, batch, action), chosen, action)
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
        tensordict.set(keys.next_key(keys.TEACHER_IN_CONTROL), holds)
        if decision.rule_state is not None:
            self.advance(decision.rule_state)
        return tensordict

    def _check_learner_action(self, action: torch.Tensor, batch: torch.Size) -> None:
        spec = self.action_spec
        if self.discrete is not None:
            self.discrete.check(action, batch, keys.LEARNER_ACTION)
        elif spec is not None and tuple(action.shape[len(batch) :]) != tuple(spec.shape):
            raise ValueError(
                f"{keys.LEARNER_ACTION!r} has shape {list(action.shape)} for the batch "
                f"{list(batch)}, but the env's action spec is {spec_text(spec)}: the learner's "
                f"head must give {list(spec.shape)} per row."
            )

    def _run_learner(self, tensordict: TensorDictBase, batch) -> None:
        with named_batch_errors("learner", self.learner, batch):
            self.learner(tensordict)

    def _wanted(self, u_t: torch.Tensor) -> torch.Tensor:
        """The rows whose label the query rule asks for, besides the teacher's own."""
        if self.query == "every":
            return torch.ones_like(u_t, dtype=torch.bool)
        if self.query == "attentive":
            return torch.isfinite(u_t)
        return torch.zeros_like(u_t, dtype=torch.bool)
