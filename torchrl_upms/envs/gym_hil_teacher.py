"""A scripted pick teacher for gym-hil's ``PandaPickCube``, as a lazy gated teacher.

The teacher reads the observation of :mod:`torchrl_upms.envs.gym_hil` (the tool's and the
cube's positions, the gripper's closure in ``[0, 1]``) and picks a phase on every row, with no
memory (a batch at a time):

* ``ABOVE``: to :data:`HOVER` above the cube, gripper opening (rising first where the tool is
  low beside the cube, so it does not push it);
* ``DESCEND``: over the cube (within :data:`XY_TOL`), down to the cube's centre;
* ``CLOSE``: at the cube (within :data:`XY_TOL` and :data:`Z_TOL`), closing the gripper by
  :data:`CLOSE_RATE` a step (the fingers follow the command over a few steps);
* ``LIFT``: closed on the cube (within :data:`HOLD`), up to :data:`LIFT_Z`.

A closed gripper away from the cube (a missed grasp) is ``ABOVE`` again: it opens and
retries. The displacement is ``clip((target - tool) / STEP, -1, 1)``.

The gate (:func:`pick_gate_ratio`) reads the learner's action of the step (the teacher says
``reads_learner_action``): it is above 1, and the teacher takes over, where the learner's
displacement would end farther from the phase's target than the tool is now (or than
:data:`POS_TOL`, whichever is more), or where its gripper command is on the wrong side of the
phase's need (closing while ``ABOVE`` or ``DESCEND``, not closing in ``CLOSE``, opening in
``LIFT``, by more than :data:`GRIP_TOL`). It is 0 where the learner does what the teacher
would, so ``U_T`` can be graded from it
(:func:`~torchrl_upms.modules.teachers.graded_uncertainty`); the gated ``U_T`` is 0 at the gate
and ``inf`` elsewhere, as for the pendulum teacher.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn

from torchrl_upms import keys
from torchrl_upms.checks import check_bool
from torchrl_upms.envs.gym_hil import ACTION_DIM, CUBE, GRIPPER, OBS_DIM, STEP, TOOL
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.modules.teachers import GatedTeacher

ABOVE, DESCEND, CLOSE, LIFT = 0, 1, 2, 3
PHASES = ("above", "descend", "close", "lift")
HOVER = 0.05  # m above the cube's centre
XY_TOL = 0.008  # m: over the cube
Z_TOL = 0.01  # m: at the cube's height
HOLD = 0.02  # m: the tool within this of the cube's centre holds it (when closed)
CLOSED = 0.99  # closure from which the gripper is closed
LIFT_Z = 0.17  # m: where the cube goes (gym-hil's success: 0.1 m above its rest at 0.02)
CLOSE_RATE = 0.25  # closure a step while closing (the gripper action 1 + CLOSE_RATE)
OPEN, KEEP = 0.0, 1.0  # gripper actions: open fully, leave as it is
POS_TOL = 0.01  # m: the gate's slack around the target
GRIP_TOL = 0.1  # the gate's slack around the gripper's neutral action 1


def _split(observation: torch.Tensor):
    if observation.shape[-1] != OBS_DIM:
        raise ValueError(
            f"the observation has {observation.shape[-1]} features; the pick teacher reads "
            f"{OBS_DIM} (make the env with make_panda_pick_env)."
        )
    return observation[..., TOOL], observation[..., CUBE], observation[..., GRIPPER : GRIPPER + 1]


def pick_plan(observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The phase ``[*B, 1]`` (int64), the target ``[*B, 3]`` and the gripper action ``[*B, 1]``
    of every row (see the module docstring).

    Examples:
        >>> obs = torch.zeros(24)
        >>> obs[15:18] = torch.tensor([0.4, 0.0, 0.08])  # the tool, away from the cube
        >>> obs[18:21] = torch.tensor([0.5, 0.0, 0.02])
        >>> phase, target, grip = pick_plan(obs)
        >>> PHASES[int(phase)], target.tolist(), float(grip)
        ('above', [0.5, 0.0, 0.07000000029802322], 0.0)
    """
    tool, cube, closure = _split(observation.float())
    offset = cube - tool
    over = offset[..., :2].norm(dim=-1, keepdim=True) < XY_TOL
    at_height = offset[..., 2:].abs() < Z_TOL
    near = offset.norm(dim=-1, keepdim=True) < HOLD
    closed = closure >= CLOSED
    lift = closed & near
    close = ~closed & near & (at_height & over | (closure > 0))
    descend = ~lift & ~close & over & ~closed
    phase = torch.full_like(closure, ABOVE, dtype=torch.int64)
    phase = torch.where(descend, DESCEND, phase)
    phase = torch.where(close, CLOSE, phase)
    phase = torch.where(lift, LIFT, phase)
    hover = cube + torch.tensor([0.0, 0.0, HOVER])
    low = tool[..., 2:] < cube[..., 2:] + HOVER / 2
    rise = torch.cat([tool[..., :2], hover[..., 2:]], -1)
    target = torch.where(low & ~over, rise, hover)
    target = torch.where(descend, cube, target)
    target = torch.where(close, tool, target)
    up = torch.cat([tool[..., :2], torch.full_like(tool[..., 2:], LIFT_Z)], -1)
    target = torch.where(lift, up, target)
    grip = torch.where(lift, 2.0, torch.where(close, KEEP + CLOSE_RATE, OPEN))
    return phase, target, grip.to(closure.dtype)


def pick_action(tensordict: TensorDictBase) -> torch.Tensor:
    """The teacher's action ``[*B, 4]`` from ``"observation"``."""
    observation = tensordict.get(keys.OBSERVATION)
    _, target, grip = pick_plan(observation)
    tool = observation[..., TOOL].float()
    return torch.cat([((target - tool) / STEP).clamp(-1.0, 1.0), grip], -1)


def pick_gate_ratio(tensordict: TensorDictBase) -> torch.Tensor:
    """``[*B, 1]``: how far the learner's action is toward the gate (1 at it; see the module
    docstring); needs ``("learner", "action")``."""
    learner = tensordict.get(keys.LEARNER_ACTION, None)
    if learner is None:
        raise KeyError(
            f"the pick teacher gates on {keys.LEARNER_ACTION!r}, which is missing: run the "
            "learner first (MixPolicyBase does, as reads_learner_action is True)."
        )
    observation = tensordict.get(keys.OBSERVATION)
    phase, target, grip = pick_plan(observation)
    tool = observation[..., TOOL].float()
    learner = learner.float()
    dist = (target - tool).norm(dim=-1, keepdim=True)
    moved = tool + STEP * learner[..., :3].clamp(-1.0, 1.0)
    best = (tool + STEP * ((target - tool) / STEP).clamp(-1.0, 1.0) - target).norm(
        dim=-1, keepdim=True
    )
    gate = torch.maximum(dist, torch.full_like(dist, POS_TOL))
    motion = ((moved - target).norm(dim=-1, keepdim=True) - best) / (gate - best).clamp_min(1e-6)
    # the gripper: the threshold on the wrong side of the phase's need, per phase
    threshold = torch.where(phase == CLOSE, KEEP + GRIP_TOL, KEEP - GRIP_TOL)
    threshold = torch.where(phase <= DESCEND, KEEP + GRIP_TOL, threshold)
    gripper = (learner[..., 3:] - grip) / (threshold - grip)
    return torch.maximum(motion, gripper).clamp_min(0.0)


def pick_should_intervene(tensordict: TensorDictBase) -> torch.Tensor:
    """Bool ``[*B, 1]``: the learner's action passes the gate (:func:`pick_gate_ratio` > 1)."""
    return pick_gate_ratio(tensordict) > 1.0


class PickTeacher(GatedTeacher):
    """The scripted pick teacher, gated on the learner's action (see the module docstring).

    Args:
        sticky: keep control while in control (needs the env's teacher-state primer).
        always: act everywhere (supervised learning; its own score).

    Examples:
        >>> from tensordict import TensorDict
        >>> obs = torch.zeros(2, 24)
        >>> obs[:, 15:18] = torch.tensor([0.4, 0.0, 0.08])
        >>> obs[:, 18:21] = torch.tensor([0.5, 0.0, 0.02])
        >>> learner = torch.tensor([[1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]])
        >>> td = TensorDict({"observation": obs, ("learner", "action"): learner}, [2])
        >>> PickTeacher().uncertainty_step(td)["teacher", "uncertainty"].squeeze(-1)  # away
        tensor([inf, 0.])
    """

    reads_learner_action = True

    def __init__(self, *, sticky: bool = False, always: bool = False) -> None:
        check_bool("sticky", sticky)
        check_bool("always", always)
        super().__init__(
            pick_action,
            pick_should_intervene,
            sticky=sticky,
            in_keys=[keys.OBSERVATION, keys.LEARNER_ACTION],
            always=always,
            ratio=pick_gate_ratio,
        )
        self.action_in_keys = [keys.OBSERVATION]  # the action step reads the observation only


def make_panda_learner(*, hidden: Sequence[int] = (64, 64), **kwargs) -> nn.Module:
    """:func:`~torchrl_upms.modules.models.make_state_learner` for the 24-d observation and
    the 4 actions (``kwargs``: its other arguments).

    Examples:
        >>> from tensordict import TensorDict
        >>> learner = make_panda_learner(hidden=(16,))
        >>> learner(TensorDict({"observation": torch.rand(3, 24)}, [3]))["learner", "action"].shape
        torch.Size([3, 4])
    """
    return make_state_learner(OBS_DIM, action_dim=ACTION_DIM, hidden=hidden, **kwargs)
