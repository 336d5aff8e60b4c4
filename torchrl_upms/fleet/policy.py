"""FleetPolicy: a mixing policy whose teacher is a fleet, with the fleet's step finished.

The mixing rule decides with the fleet's ``U_T`` (``inf`` where no teacher attends), but some
rules hand the teacher rows whatever it reports (DAgger's beta, the teacher-only episode 0) or
query it on every row (``query="every"``). The wrapper makes the fleet's rules hold on every
row after the rule: where no teacher attends (or the robot idles for its reset) the teacher
neither acts (the learner's action runs instead, ``("mix", "source")`` says learner) nor
labels (``("teacher", "queried")`` is cleared) nor keeps control; an idle robot executes the
no-op (zeros). So labels come only from attended robots, and they are what the label rule
aggregates into the shared learner's dataset.

With ``teleoperate=True`` an attended robot is teleoperated, as in Fleet-DAgger (an allocated
human's action always runs: ``iflb/parallel_experiment.py`` lines 169-204 of
BerkeleyAutomation/ifl_benchmark at d35f0f8): wherever a teacher attends and the robot does not
idle, the teacher acts and labels, whatever the rule chose; the rule only supplies the signals
the priority reads. The rule's own models saw its choice (a conformal rule's tracker learns
only from the rows its rule gave the teacher).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms.fleet.teacher import FleetTeacher
    >>> from torchrl_upms.mixing import BetaMixPolicy
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> from torchrl_upms.modules.teachers import GatedTeacher
    >>> script = GatedTeacher(lambda td: -td["observation"][..., :2],
    ...                       lambda td: td["observation"][..., :1] > 0, sticky=False)
    >>> fleet = FleetTeacher(script, num_robots=4, num_teachers=1, priority="random")
    >>> policy = FleetPolicy(BetaMixPolicy(fleet, make_state_learner(3), p=1.0))
    >>> td = policy(TensorDict({"observation": torch.ones(4, 3), **fleet.initial_state(4)}, [4]))
    >>> int(td["teacher", "queried"].sum()), td["mix", "source"].flatten().tolist().count(0)
    (1, 1)
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Composite

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_instance
from torchrl_upms.fleet.teacher import FleetTeacher
from torchrl_upms.mixing.base import MixPolicyBase

FLEET_OUT = (
    keys.FLEET_TEACHER,
    keys.FLEET_ATTENDED,
    keys.FLEET_RESET_LEFT,
    keys.FLEET_IDLE,
    keys.FLEET_RESET_DONE,
    keys.FLEET_PRIORITY,
)


class FleetPolicy(TensorDictModuleBase):
    """``policy`` (a mixing policy built on a :class:`FleetTeacher`) with the fleet's rules
    enforced on every row (module docstring).

    Args:
        policy: the mixing policy; its teacher must be a :class:`FleetTeacher`, whose
            priority is bound to it here (it names what it needs of the policy, before any
            step).
        teleoperate: the teacher acts on every attended robot that does not idle (module
            docstring); False: the rule decides who acts there; None: the fleet's
            ``teleoperate``.
    """

    def __init__(self, policy: MixPolicyBase, *, teleoperate: bool | None = None) -> None:
        check_instance("policy", policy, MixPolicyBase)
        if teleoperate is not None:
            check_bool("teleoperate", teleoperate)
        if not isinstance(policy.teacher, FleetTeacher):
            raise TypeError(
                f"FleetPolicy needs a mixing policy built on a FleetTeacher, got one on "
                f"{type(policy.teacher).__name__}."
            )
        super().__init__()
        self.policy = policy
        self.fleet: FleetTeacher = policy.teacher
        self.teleoperate = self.fleet.teleoperate if teleoperate is None else teleoperate
        self.fleet.bind(policy)
        self.in_keys = list(policy.in_keys)
        self.out_keys = [*policy.out_keys, *(k for k in FLEET_OUT if k not in policy.out_keys)]

    @property
    def spec(self) -> Composite:
        """The mixing policy's spec."""
        return self.policy.spec

    @property
    def episode(self) -> int:
        """The mixing policy's episode."""
        return self.policy.episode

    def set_episode(self, episode: int, horizon: int | None = None) -> None:
        """Tells the mixing policy a new episode starts."""
        self.policy.set_episode(episode, horizon)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The mixing policy's step on the fleet: a row the rule gave the teacher but no teacher
        attends is the learner's, an idle robot's action is zero, and the teacher counts as
        queried and in control only where one attends."""
        tensordict = self.policy(tensordict)
        idle = tensordict.get(keys.FLEET_IDLE)
        helped = (tensordict.get(keys.FLEET_TEACHER) >= 0) & ~idle
        source = tensordict.get(keys.MIX_SOURCE)
        absent = (source == keys.SOURCE_TEACHER) & ~helped
        action = tensordict.get(keys.ACTION)
        action = torch.where(absent, tensordict.get(keys.LEARNER_ACTION).to(action.dtype), action)
        held = keys.next_key(keys.TEACHER_IN_CONTROL)
        queried, holds = tensordict.get(keys.TEACHER_QUERIED), tensordict.get(held)
        if self.teleoperate:
            driven = helped & (source != keys.SOURCE_TEACHER)
            action = self._teleoperated(tensordict, driven, action)
            source = torch.where(helped, keys.SOURCE_TEACHER, source)
            queried, holds = queried | helped, holds | driven
        action = torch.where(idle, torch.zeros_like(action), action)
        tensordict.set(keys.ACTION, action)
        tensordict.set(keys.MIX_SOURCE, torch.where(absent, keys.SOURCE_LEARNER, source))
        tensordict.set(keys.TEACHER_QUERIED, queried & helped)
        tensordict.set(held, holds & helped)
        return tensordict

    def _teleoperated(
        self, tensordict: TensorDictBase, driven: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """``action`` with the teacher's action on the ``driven`` rows (attended, the rule gave
        them another source), which it is asked for now; ``("teacher", "action")`` too."""
        n = tensordict.batch_size.numel()
        rows = driven.reshape(-1)
        if not bool(rows.any()):
            return action
        asked = self.fleet.action_step(tensordict[rows.reshape(tensordict.batch_size)])
        values = asked.get(keys.TEACHER_ACTION).reshape(int(rows.sum()), -1)
        teacher_action = tensordict.get(keys.TEACHER_ACTION).clone()
        teacher_action.reshape(n, -1)[rows] = values.to(teacher_action.dtype)
        tensordict.set(keys.TEACHER_ACTION, teacher_action)
        out = action.clone()
        out.reshape(n, -1)[rows] = values.to(out.dtype)
        return out
