"""Fleet-DAgger's two priorities, random and C.U.R., and the lexicographic rank they share.

They follow its benchmark (BerkeleyAutomation/ifl_benchmark at d35f0f8, ``iflb/allocations/``
and the paper's run scripts ``scripts/*.sh``, ``scripts/args_*.txt``), read for facts; each
class says where it differs. Registered in :mod:`~torchrl_upms.fleet.priorities`.

Examples:
    >>> RandomPriority(action_budget=300, num_steps=100).mean_busy  # teachers busy on average
    3.0
    >>> CURPriority(uncertainty_thresh=0.05, warmup_penalty=50).warmup_penalty
    50
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_int, check_probability, check_real
from torchrl_upms.fleet.priority_registry import Priority, PriorityContext, check_policy_has

NONE = float("-inf")


def lexicographic(columns: list[torch.Tensor], tie: torch.Tensor) -> torch.Tensor:
    """Float ranks ``[N]`` of the lexicographic order of ``columns`` (the first decides first),
    ties broken by ``tie``: the highest row gets ``N - 1``.

    Examples:
        >>> import torch
        >>> lexicographic([torch.tensor([1.0, 0.0, 1.0]), torch.tensor([0.0, 9.0, 2.0])],
        ...               torch.zeros(3)).tolist()
        [1.0, 0.0, 2.0]
    """
    order = torch.argsort(tie, stable=True)
    for column in reversed(columns):
        order = order[torch.argsort(column[order], stable=True)]
    rank = torch.empty_like(tie, dtype=torch.float32)
    rank[order] = torch.arange(len(tie), dtype=torch.float32, device=tie.device)
    return rank


def locked_robots(tensordict: TensorDictBase, context: PriorityContext) -> torch.Tensor:
    """Bool ``[N]``: a teacher attends the robot and may not leave it this step (fewer than
    ``t_T`` steps there, or resetting it), as :func:`~torchrl_upms.fleet.allocation.allocate`
    keeps it."""
    teacher = tensordict.get(keys.FLEET_TEACHER).reshape(-1)
    attended = tensordict.get(keys.FLEET_ATTENDED).reshape(-1)
    return (teacher >= 0) & ((attended < context.min_time) | context.blocked)


class RandomPriority(Priority):
    """Uniform random priorities; with ``action_budget``, the reference's budgeted random.

    Without a budget every robot wants a teacher (the reference with ``free_humans`` off,
    ``random_allocation.py`` lines 10-12): every teacher is always busy. With one
    (``random_allocation.py`` lines 13-47, ``cfg/random_allocation.yaml`` lines 1-8, the paper's
    budgets in ``scripts/random.sh``), each step draws how many teachers are busy, ``round(
    N(action_budget / num_steps, (std_dev * M)^2))`` clipped to ``[0, M]`` (lines 20-23), keeps
    the robots whose teacher may not leave yet (lines 24-33: ``t_T`` not spent, or resetting),
    at least as many as those (line 36), fills the rest with random robots (violators first
    with ``constraints``, lines 37-46) and leaves every other robot wanting none, so the
    expected attended steps over ``num_steps`` mixed steps meet the budget. In the protocol's
    teacher-only episode every robot wants a teacher (the demonstrations are no part of the
    budget, as the reference's offline pretraining is none of its human actions).

    Args:
        action_budget: the attended robot-steps to spend over ``num_steps`` steps (None: no
            budget, every teacher busy).
        num_steps: the mixed steps the budget is spread over (required with a budget).
        std_dev: the busy count's standard deviation as a share of M (0.1 there).
        constraints: robots waiting for a reset are sent a teacher first.
    """

    def __init__(
        self,
        action_budget: float | None = None,
        num_steps: int | None = None,
        std_dev: float = 0.1,
        constraints: bool = False,
    ) -> None:
        super().__init__()
        check_real("action_budget", action_budget, low=0, optional=True)
        check_int("num_steps", num_steps, low=1, optional=True)
        check_real("std_dev", std_dev, low=0)
        check_bool("constraints", constraints)
        if (action_budget is None) != (num_steps is None):
            raise ValueError(
                "RandomPriority: action_budget and num_steps are given together (the budget is "
                f"spread over num_steps steps), got action_budget={action_budget!r} and "
                f"num_steps={num_steps!r}."
            )
        self.action_budget, self.num_steps = action_budget, num_steps
        self.std_dev, self.constraints = float(std_dev), bool(constraints)

    @property
    def mean_busy(self) -> float | None:
        """The teachers busy per step on average (None without a budget)."""
        if self.action_budget is None or self.num_steps is None:
            return None
        return float(self.action_budget) / self.num_steps

    def forward(self, tensordict: TensorDictBase, context: PriorityContext) -> torch.Tensor:
        draw = context.tie_break(len(context.u_learner))
        mean = self.mean_busy
        if mean is None or context.teacher_only:
            return draw
        m = context.num_teachers
        noise = float(torch.randn(1, generator=context.generator))
        busy = min(max(0, round(mean + noise * self.std_dev * m)), m)
        locked = locked_robots(tensordict, context)
        busy = max(busy, int(locked.sum()))
        score = draw + float(self.constraints) * (context.blocked & ~locked).float()
        score = torch.where(locked, 2.0 + draw, score)
        top = torch.topk(score, busy).indices
        out = torch.full_like(draw, NONE)
        out[top] = score[top]
        return out


class CURPriority(Priority):
    """C.U.R.: robots sorted by Constraint violation, then Uncertainty, then Risk, ties random.

    As ``CUR_allocation.py`` (lines 22-72) and its defaults (``cfg/CUR_allocation.yaml``): C is
    1 for a robot waiting for its hard reset, for at most ``int(cv_thresh * M)`` of them in
    robot order (lines 30-38); U is the learner's ``U_L`` as a fraction of the largest action
    variance, 0 below ``uncertainty_thresh`` (lines 46-48; the reference's ensemble variance
    over the action's range, ``agents/impl/bc.py`` lines 120-126); R is the safety critic's
    risk, 0 below ``risk_thresh`` (lines 42-44); a robot whose factors in ``order`` are all 0
    (or C at -1) wants no teacher (``free_humans``, lines 50-54, 69-70). The warm-up penalty
    (lines 32-33): for the first ``warmup_penalty`` mixed steps a violator's C is -1, so it is
    sent no teacher (the paper's scripts pass 1000, 250 and 2500 of 10,005 steps,
    ``scripts/CUR.sh`` lines 3, 7, 11; the yaml's default is 0). The paper's thresholds are
    ``uncertainty_thresh`` 0.05 (Humanoid, Anymal: ``scripts/args_humanoid.txt`` line 13,
    ``args_anymal.txt``) and 0.15 (AllegroHand), not the yaml's 0.2. ``order="UC"`` is
    Fleet-EnsembleDAgger (``scripts/ensembledagger.sh``), ``order="C"`` the benchmark's BC
    baseline (``scripts/BC.sh``: teachers only reset robots).

    Differs: U is whatever the learner reports (MC dropout or an ensemble's variance), R needs
    a rule with a safety critic (``thrifty-dagger``, ``upms-risk``), else use ``order="CU"``.
    ``uncertainty_quantile`` (not in the reference) sets the threshold to that quantile of the
    learner's own ``U_L`` fraction over the last ``window`` mixed steps of every robot, this
    one included: a threshold on the learner's scale, whatever its uncertainty measures.

    Args:
        order: a permutation or subset of ``"CUR"``.
        cv_thresh, uncertainty_thresh, risk_thresh: as the reference's.
        free_teachers: robots with every factor 0 want no teacher.
        warmup_penalty: the mixed steps during which a violator's C is -1 (``>= 0``).
        uncertainty_quantile: None (``uncertainty_thresh``), or a quantile in ``(0, 1)``.
        window: the mixed steps the quantile is taken over (``>= 1``).
    """

    steps: torch.Tensor

    def __init__(
        self,
        order: str = "CUR",
        cv_thresh: float = 1.0,
        uncertainty_thresh: float = 0.2,
        risk_thresh: float = 0.5,
        free_teachers: bool = True,
        warmup_penalty: int = 0,
        uncertainty_quantile: float | None = None,
        window: int = 128,
    ) -> None:
        super().__init__()
        if not isinstance(order, str) or not order or len(set(order)) != len(order):
            raise ValueError(f"order must be a permutation or subset of 'CUR', got {order!r}.")
        if not set(order) <= set("CUR"):
            raise ValueError(f"order must be a permutation or subset of 'CUR', got {order!r}.")
        check_real("cv_thresh", cv_thresh, low=0)
        check_real("uncertainty_thresh", uncertainty_thresh, low=0)
        check_probability("risk_thresh", risk_thresh)
        check_bool("free_teachers", free_teachers)
        check_int("warmup_penalty", warmup_penalty, low=0)
        if uncertainty_quantile is not None:
            check_real(
                "uncertainty_quantile",
                uncertainty_quantile,
                0.0,
                1.0,
                low_open=True,
                high_open=True,
            )
        check_int("window", window, low=1)
        self.order, self.cv_thresh = order, float(cv_thresh)
        self.uncertainty_thresh, self.risk_thresh = float(uncertainty_thresh), float(risk_thresh)
        self.free_teachers, self.warmup_penalty = bool(free_teachers), int(warmup_penalty)
        self.uncertainty_quantile, self.window = uncertainty_quantile, int(window)
        self.register_buffer("steps", torch.zeros((), dtype=torch.int64))  # mixed steps seen
        self.history: torch.Tensor | None = None  # [window, N] U_L fractions (NaN: none yet)

    def bind(self, policy) -> None:
        if "R" in self.order:
            what = f"a safety critic (order {self.order!r} has R; without one use order='CU')"
            check_policy_has(policy, "critic", "cur", what)

    def get_extra_state(self) -> dict:
        """The quantile's window of ``U_L`` (None without ``uncertainty_quantile``)."""
        return {"history": self.history}

    def set_extra_state(self, state: dict) -> None:
        """Restores what :meth:`get_extra_state` saved."""
        self.history = state["history"]

    def threshold(self, u: torch.Tensor, mixed: bool) -> float:
        """The U threshold of this step (the quantile's window updated on a mixed step)."""
        if self.uncertainty_quantile is None:
            return self.uncertainty_thresh
        if self.history is None or self.history.shape[1] != len(u):
            self.history = torch.full((self.window, len(u)), float("nan"))
        if mixed:
            self.history[int(self.steps) % self.window] = u.detach().float().cpu()
        if bool(torch.isnan(self.history).all()):
            return float("inf")
        return float(torch.nanquantile(self.history, float(self.uncertainty_quantile)))

    def forward(self, tensordict: TensorDictBase, context: PriorityContext) -> torch.Tensor:
        blocked, mixed = context.blocked, not context.teacher_only
        cap = int(self.cv_thresh * context.num_teachers)
        cv = (blocked & (blocked.long().cumsum(0) <= cap)).float()
        if int(self.steps) < self.warmup_penalty:
            cv = -blocked.float()
        factors = {"C": cv}
        u = context.u_learner / context.max_variance
        factors["U"] = torch.where(u < self.threshold(u, mixed), 0.0, u)
        if "R" in self.order:
            risk = context.risk(tensordict)
            factors["R"] = torch.where(risk < self.risk_thresh, 0.0, risk)
        if mixed:
            self.steps += 1
        columns = [factors[f] for f in self.order]
        rank = lexicographic(columns, context.tie_break(len(blocked)))
        if not self.free_teachers:
            return rank
        wants = torch.stack(columns).gt(0).any(0)
        return torch.where(wants, rank, NONE)
