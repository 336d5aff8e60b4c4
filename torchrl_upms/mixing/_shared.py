"""What several mixing rules share: argument and value checks, the exploration mode, the seed
of a rule's model, the teacher state, the graded teacher uncertainty, and chunked evaluation.

Private to :mod:`torchrl_upms.mixing`; its public face re-exports what users call.
"""

from __future__ import annotations

import contextlib
import numbers
from collections.abc import Callable

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_upms import keys
from torchrl_upms.modules.teachers import graded_uncertainty, has_gate_ratio

ACTION_KEYS = {
    keys.SOURCE_TEACHER: keys.TEACHER_ACTION,
    keys.SOURCE_LEARNER: keys.LEARNER_ACTION,
    keys.SOURCE_EXPLORER: keys.EXPLORER_ACTION,
}


# ---------------------------------------------------------------- checks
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


def check_uncertainty(tensordict: TensorDictBase, key: NestedKey) -> torch.Tensor:
    """Reads an uncertainty and checks it is ``[*B, 1]``, not NaN and not negative.

    Raises:
        KeyError: the key is missing (named).
        ValueError: wrong shape (both shapes given), NaN or negative values (key named).

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({("learner", "uncertainty"): torch.zeros(3, 2)}, [3])
        >>> check_uncertainty(td, ("learner", "uncertainty"))
        Traceback (most recent call last):
        ...
        ValueError: ('learner', 'uncertainty') must have shape [*batch, 1] = [3, 1], got [3, 2].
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


def refuse_discrete(policy, why: str) -> None:
    """A ``ValueError`` naming the rule and the action spec where ``policy`` has a discrete
    action spec that its rule cannot take (``why``)."""
    if getattr(policy, "discrete", None) is not None:
        raise ValueError(
            f"{type(policy).__name__} cannot run on the discrete action spec "
            f"{policy.discrete!r}: {why}."
        )


def require_spec(policy_cls: type, observation_spec) -> None:
    """A rule with a model sized from the observations cannot guess them."""
    if observation_spec is None:
        raise ValueError(
            f"{policy_cls.__name__} needs observation_spec (the env's unbatched observation "
            "spec, e.g. env.observation_spec_unbatched) to size its model; the trainer passes "
            "it."
        )


# ----------------------------------------------------------- what rules read
def is_deterministic() -> bool:
    """True under a non-random exploration type (DETERMINISTIC, MODE, MEAN, MEDIAN)."""
    etype = exploration_type()
    return etype is not None and etype != ExplorationType.RANDOM


def default_seed(seed: int | None) -> int:
    """The seed of a rule's model: ``seed``, or by default the run's (``torch.initial_seed()``,
    read without drawing from the global RNG)."""
    return torch.initial_seed() % 2**31 if seed is None else int(seed)


def in_control(tensordict: TensorDictBase, rule: str) -> torch.Tensor:
    """``("teacher", "in_control")`` as bool ``[*B, 1]``, or a KeyError naming the fix."""
    value = tensordict.get(keys.TEACHER_IN_CONTROL, None)
    if value is None:
        raise KeyError(
            f"{rule} reads {keys.TEACHER_IN_CONTROL!r} (who drove last step), which is missing: "
            "append teacher_state_primer() to the env (with_teacher_state(env))."
        )
    return value.reshape(*tensordict.batch_size, 1).bool()


def chunked(
    fn: Callable[[TensorDictBase], torch.Tensor], rows: TensorDictBase, size: int = 1024
) -> torch.Tensor:
    """``fn`` over ``rows`` in chunks of ``size`` (bounded memory for image rows)."""
    return torch.cat([fn(rows[i : i + size]) for i in range(0, len(rows), size)])


# ------------------------------------------------------- the graded teacher
def check_graded(rule: str, teacher) -> None:
    """A ``ValueError`` unless ``teacher`` can grade its absence (``gate_ratio``)."""
    if not has_gate_ratio(teacher):
        raise ValueError(
            f"{rule}(graded=True) needs a teacher with gate_ratio(tensordict) (how far toward "
            f"its gate, 1 at the gate); {type(teacher).__name__} has none: give GatedTeacher a "
            "ratio=."
        )


def graded_absence(teacher, tensordict: TensorDictBase, u_t: torch.Tensor, scale: float):
    """``u_t`` with every absent row's ``inf`` made :func:`~torchrl_upms.modules.teachers.
    graded_uncertainty` of the teacher's gate ratio (``scale`` at half the gate's distance)."""
    ratio = teacher.gate_ratio(tensordict).reshape(u_t.shape)
    return torch.where(torch.isinf(u_t), graded_uncertainty(ratio, scale), u_t)
