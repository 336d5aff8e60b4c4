"""TeacherQuery: the teacher's actions of one policy call, asked at most once per row; and
the explorer's, run only on the rows it drives."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec

from torchrl_upms import keys
from torchrl_upms.contracts import LazyTeacher
from torchrl_upms.modules.discrete_actions import DiscreteActions, spec_text


def select_rows(
    tensordict: TensorDictBase, in_keys: Sequence[NestedKey] | None, mask: torch.Tensor
) -> TensorDictBase:
    """``tensordict[mask]``, indexing only ``in_keys`` (every entry when None).

    With ``in_keys`` and a mask of every row, the selection flattened to ``[N]`` is returned
    instead: the same values, with no row copied (one env, DAgger's every-row queries).
    """
    if in_keys is not None:
        tensordict = tensordict.select(*in_keys, strict=False)
        if bool(mask.all()):
            return tensordict.reshape(-1)
    return tensordict[mask]


def explorer_actions(
    policy, tensordict: TensorDictBase, explores: torch.Tensor, like: torch.Tensor
) -> torch.Tensor:
    """``policy.explorer``'s actions on the ``explores`` rows, zeros elsewhere (shaped
    ``like``); a ``RuntimeError`` naming the rule when it chose an explorer it has none of."""
    if policy.explorer is None:
        raise RuntimeError(f"{type(policy).__name__} chose the explorer but has none.")
    mask = explores.reshape(tensordict.batch_size)
    out = torch.zeros_like(like)
    rows = select_rows(tensordict, list(policy.explorer.in_keys), mask)
    values = policy.explorer(rows).get(keys.EXPLORER_ACTION)
    out[mask] = values.to(out.dtype).reshape(out[mask].shape)
    return out


class TeacherQuery:
    """The teacher's actions ``[*B, A]`` for one call of a mixing policy.

    A lazy teacher (:class:`~torchrl_upms.contracts.LazyTeacher`) runs its ``action_step``
    only on the rows asked for, each row at most once; an eager teacher's
    ``("teacher", "action")`` is read from the tensordict. Rows never asked hold zeros.

    Args:
        teacher: the teacher module.
        tensordict: the batch of this call (the teacher's uncertainty step already ran).
        like: a tensor shaped like the action (the learner's), for shape, dtype and device.
        spec: the env's action spec: the teacher's actions are checked against it (their size,
            and for a discrete spec their encoding), a ``ValueError`` naming
            ``("teacher", "action")`` and the spec otherwise; None: no check.
        discrete: ``spec``'s encoding when the caller holds it already (a mixing policy
            derives it once, not every step); derived from ``spec`` otherwise.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_upms.modules.teachers import GatedTeacher
        >>> obs = lambda td: td["observation"]
        >>> teacher = GatedTeacher(lambda td: obs(td) * 2, lambda td: obs(td) > 0)
        >>> td = TensorDict({"observation": torch.tensor([[1.0], [2.0]])}, [2])
        >>> query = TeacherQuery(teacher, td, like=torch.zeros(2, 1))
        >>> query(torch.tensor([True, False])).flatten().tolist(), query.asked.tolist()
        ([2.0, 0.0], [True, False])
    """

    def __init__(
        self,
        teacher: TensorDictModuleBase,
        tensordict: TensorDictBase,
        like: torch.Tensor,
        spec: TensorSpec | None = None,
        discrete: DiscreteActions | None = None,
    ) -> None:
        self.teacher = teacher
        self.spec = spec
        self.discrete = discrete if discrete is not None else DiscreteActions.from_spec(spec)
        self.tensordict = tensordict
        self.lazy = isinstance(teacher, LazyTeacher)
        self.actions = torch.zeros_like(like)
        self.asked = torch.zeros(tensordict.batch_size, dtype=torch.bool, device=like.device)

    def __call__(self, mask: torch.Tensor) -> torch.Tensor:
        """The actions, asking the teacher on the ``mask`` rows not asked yet."""
        td = self.tensordict
        new = mask.reshape(td.batch_size) & ~self.asked
        if not bool(new.any()):
            return self.actions
        every = bool(new.all())  # every row (one env, DAgger...): no row indexing
        if self.lazy:
            rows = select_rows(td, getattr(self.teacher, "action_in_keys", None), new)
            values = self.teacher.action_step(rows).get(keys.TEACHER_ACTION)
        else:
            values = td.get(keys.TEACHER_ACTION, None)
            if values is None:
                raise KeyError(f"The teacher did not write {keys.TEACHER_ACTION!r}.")
            values = values if every else values[new]
        target = self.actions.shape if every else self.actions[new].shape
        if self.spec is not None:
            self._check(values, target, int(new.sum()))
        if every:
            self.actions.copy_(values.reshape(self.actions.shape))
        else:
            self.actions[new] = values.to(self.actions.dtype).reshape(target)
        self.asked = self.asked | new
        return self.actions

    def _check(self, values: torch.Tensor, target: torch.Size, rows: int) -> None:
        """The teacher's ``values`` for ``rows`` rows fit ``target`` and the action spec."""
        if values.numel() != target.numel():
            raise ValueError(
                f"The teacher wrote {keys.TEACHER_ACTION!r} of shape {list(values.shape)} for "
                f"{rows} rows, but the env's action spec is {spec_text(self.spec)} (the learner "
                f"writes {list(self.actions.shape[len(self.asked.shape) :])} per row)."
            )
        if self.discrete is not None:
            flat = values.reshape(rows, *target[len(target) - len(self.discrete.shape) :])
            self.discrete.check(flat, (rows,), keys.TEACHER_ACTION)
