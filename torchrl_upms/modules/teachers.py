"""The teacher protocol and a gated (intervening) teacher.

A teacher reports how uncertain it is (``("teacher", "uncertainty")``, ``U_T >= 0``,
``inf`` when it is not attending) and, when asked, an action (``("teacher", "action")``).
:class:`~torchrl_upms.mixing.upms.RationalMixPolicy` accepts two kinds of teacher:

* any :class:`~tensordict.nn.TensorDictModuleBase` writing both keys on every row, or
* a :class:`TeacherBase` (any :class:`~torchrl_upms.contracts.LazyTeacher`: an
  ``uncertainty_step`` and an ``action_step``): the mixing
  policy calls ``uncertainty_step`` on the whole batch and ``action_step`` only on the rows
  whose teacher action is needed, so an expensive or human teacher is asked only then.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Binary
from torchrl.envs import EnvBase, TensorDictPrimer, TransformedEnv

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_callable, check_instance


def graded_uncertainty(ratio: torch.Tensor, scale: float) -> torch.Tensor:
    """A teacher uncertainty falling continuously as the state nears the gate.

    ``U_T = scale * (1 / ratio - 1)`` for ``ratio < 1`` (``ratio``: how far toward the gate, see
    :meth:`GatedTeacher.gate_ratio`), 0 from the gate on, ``inf`` at the ideal state: the
    library's continuous option beside the binary 0 / inf gate; ``U_T = scale`` at half the
    gate's distance.

    Examples:
        >>> graded_uncertainty(torch.tensor([0.0, 0.5, 1.0, 2.0]), scale=0.01)
        tensor([   inf, 0.0100, 0.0000, 0.0000])
    """
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale!r}.")
    ratio = torch.as_tensor(ratio, dtype=torch.float32)
    if bool(torch.isnan(ratio).any()) or bool((ratio < 0).any()):
        raise ValueError("the gate ratio must be >= 0 and not NaN.")
    return (scale * (1.0 / ratio - 1.0)).clamp_min(0.0)


def has_gate_ratio(teacher) -> bool:
    """Whether ``teacher`` can tell how far each state is toward its gate (``gate_ratio``)."""
    if isinstance(teacher, GatedTeacher):
        return teacher.ratio is not None
    return callable(getattr(teacher, "gate_ratio", None))


def teacher_state_primer() -> TensorDictPrimer:
    """A transform that carries ``("teacher", "in_control")`` from step to step.

    :class:`~torchrl_upms.mixing.base.MixPolicyBase` writes
    ``("next", "teacher", "in_control")`` (did the teacher act this step?); this primer
    declares the key in the env's observation spec so that TorchRL carries it to the next
    step, and resets it to ``False`` at every reset. A sticky :class:`GatedTeacher` reads it.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), teacher_state_primer())
        >>> bool(env.reset()["teacher", "in_control"])
        False
    """
    spec = Binary(n=1, shape=(1,), dtype=torch.bool)
    return TensorDictPrimer({keys.TEACHER_IN_CONTROL: spec}, default_value=False, expand_specs=True)


def with_teacher_state(env: EnvBase) -> TransformedEnv:
    """``env`` with :func:`teacher_state_primer` appended: the one way every env factory of
    the library attaches the teacher's carried state.

    Examples:
        >>> from torchrl.envs import GymEnv
        >>> env = with_teacher_state(GymEnv("Pendulum-v1"))
        >>> env.reset()["teacher", "in_control"].shape
        torch.Size([1])
    """
    if isinstance(env, TransformedEnv):
        env.append_transform(teacher_state_primer())
        return env
    return TransformedEnv(env, teacher_state_primer())


class TeacherBase(TensorDictModuleBase):
    """Base class of teachers with separate uncertainty and action steps.

    Subclasses implement :meth:`uncertainty_step` (cheap, runs on every row) and
    :meth:`action_step` (possibly expensive, runs only on the rows that need it).
    Called as a module, a teacher runs both steps on every row.
    """

    out_keys = [keys.TEACHER_UNCERTAINTY, keys.TEACHER_ACTION]

    def uncertainty_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``("teacher", "uncertainty")`` ``[*B, 1]`` for every row."""
        raise NotImplementedError

    def action_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``("teacher", "action")`` for every row of ``tensordict``."""
        raise NotImplementedError

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Both steps on every row: :meth:`uncertainty_step`, then :meth:`action_step`."""
        self.uncertainty_step(tensordict)
        return self.action_step(tensordict)


class GatedTeacher(TeacherBase):
    """A teacher that is either fully attentive (``U = 0``) or absent (``U = inf``).

    This is the simulated teacher of the UPMS experiments and the model of a human with an
    intervention button: ``U_T = 0`` where ``should_intervene`` says so or, with ``sticky``,
    where the teacher was in control the previous step (``("teacher", "in_control")``, carried
    by :func:`teacher_state_primer`); elsewhere ``U_T = inf`` and it gives no action.

    Args:
        act: a module writing ``("teacher", "action")``, or a callable
            ``tensordict -> action tensor``. Only ever called on the rows that need it.
        should_intervene: a callable ``tensordict -> bool tensor`` of shape ``[*B]`` or
            ``[*B, 1]``.
        sticky: keep attending while in control (hysteresis). Needs
            :func:`teacher_state_primer` on the env.
        in_keys: the keys ``act`` reads; only those are copied for the rows it is asked on.
            Defaults to ``act.in_keys`` when ``act`` is a module, else every entry.
        always: attend on every row (``U_T = 0``), whatever ``should_intervene`` says: the
            teacher's own score, or a rule that should weigh an attentive teacher everywhere;
            the sticky hold is then moot and off. Not needed for the rules that ask the
            teacher on every row anyway (``supervised``, ``ensemble-dagger``,
            ``label_every_step=True``): they ask its action whatever its gate says.
        ratio: an optional callable ``tensordict -> [*B, 1]``: how far the state is toward the
            gate (``>= 1`` where ``should_intervene`` fires, 0 at the ideal state), read by a
            graded teacher uncertainty (:func:`graded_uncertainty`, :meth:`gate_ratio`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> teacher = GatedTeacher(
        ...     lambda td: -td["observation"][..., :1],
        ...     lambda td: td["observation"][..., 0].abs() > 0.5,
        ...     sticky=False,
        ... )
        >>> td = TensorDict({"observation": torch.tensor([[0.9], [0.1]])}, [2])
        >>> teacher.uncertainty_step(td)["teacher", "uncertainty"].squeeze(-1)
        tensor([0., inf])
    """

    def __init__(
        self,
        act: TensorDictModuleBase | Callable[[TensorDictBase], torch.Tensor],
        should_intervene: Callable[[TensorDictBase], torch.Tensor],
        *,
        sticky: bool = True,
        in_keys: Sequence[NestedKey] | None = None,
        always: bool = False,
        ratio: Callable[[TensorDictBase], torch.Tensor] | None = None,
    ) -> None:
        check_callable("act", act)
        check_callable("should_intervene", should_intervene)
        check_callable("ratio", ratio, optional=True)
        check_bool("sticky", sticky)
        check_bool("always", always)
        check_instance("in_keys", in_keys, (list, tuple), optional=True)
        super().__init__()
        self.act = act
        self.should_intervene = should_intervene
        self.ratio = ratio
        self.always = bool(always)
        sticky = sticky and not self.always
        self.sticky = sticky
        if in_keys is None:
            in_keys = getattr(act, "in_keys", None)
        # What the action step reads (None: unknown, it gets every entry of its rows).
        self.action_in_keys = None if in_keys is None else list(in_keys)
        in_keys = list(in_keys or [])
        if sticky and keys.TEACHER_IN_CONTROL not in in_keys:
            in_keys.append(keys.TEACHER_IN_CONTROL)
        self.in_keys = in_keys

    def gate(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Bool ``[*B, 1]``: where the teacher wants to step in (everywhere if ``always``),
        without the sticky hold."""
        batch = tensordict.batch_size
        if self.always:
            return torch.ones(*batch, 1, dtype=torch.bool, device=tensordict.device)
        return torch.as_tensor(self.should_intervene(tensordict), dtype=torch.bool).reshape(
            *batch, 1
        )

    def gate_ratio(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``[*B, 1]``: how far toward the gate each state is (1 at the gate); needs ``ratio``."""
        if self.ratio is None:
            raise ValueError(f"{type(self).__name__} was built without ratio=: no gate_ratio.")
        return torch.as_tensor(self.ratio(tensordict)).reshape(*tensordict.batch_size, 1)

    def attending(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Bool ``[*B, 1]``: where the teacher attends (``U_T = 0``)."""
        batch = tensordict.batch_size
        attend = self.gate(tensordict)
        if self.sticky:
            in_control = tensordict.get(keys.TEACHER_IN_CONTROL, None)
            if in_control is None:
                raise KeyError(
                    f"{type(self).__name__}(sticky=True) reads {keys.TEACHER_IN_CONTROL!r}, "
                    "which is missing: append `teacher_state_primer()` to the env "
                    "(env.append_transform(teacher_state_primer())) or pass sticky=False."
                )
            attend = attend | in_control.reshape(*batch, 1).bool()
        return attend

    def uncertainty_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        attend = self.attending(tensordict)
        u = torch.where(attend, 0.0, torch.inf).to(torch.float32)
        tensordict.set(keys.TEACHER_UNCERTAINTY, u)
        return tensordict

    def action_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if isinstance(self.act, TensorDictModuleBase):
            return self.act(tensordict)
        tensordict.set(keys.TEACHER_ACTION, self.act(tensordict))
        return tensordict
