"""gym-hil's ``PandaPickCube`` (LeRobot's human-in-the-loop MuJoCo env) as a TorchRL env.

The ``gym-hil`` extra (``gym-hil==0.1.14``, MuJoCo 3). The env is gym-hil's base
``PandaPickCubeGymEnv`` under its own end-effector wrappers (``gym_hil.wrap_env``, as its
``gym_hil/PandaPickCube-v0`` id builds it) with no reset delay, state observations and a cube
drawn anew at every reset; an episode lasts at most ``max_steps`` (100, as gym-hil registers
it) and ends when the cube is lifted 0.1 m (reward 1) or leaves its area. MuJoCo builds a
renderer in any case: without a display it needs ``MUJOCO_GL=egl`` in the environment before
Python starts (torchrl imports MuJoCo, which reads it then) and the Debian packages
``libegl1`` and ``libgl1-mesa-dri``; without either, making the env raises, naming the fix.

Keys, on every reset and step (see :mod:`torchrl_upms.envs.gym_hil_gym` for the layout):
``"observation"`` ``[*B, 24]``; ``"out_of_bounds"`` ``[*B, 1]``: the step's command takes the
tool out of gym-hil's workspace box (the env holds it at the wall: against a side, or into
the table at z = 0), or the cube has left its area (gym-hil's failure ending), the violation
the trainer counts; ``("safety", "success")``: gym-hil's own success (the cube lifted);
:data:`TAKEOVER` and :data:`TELEOP_ACTION`: gym-hil's ``info["is_intervention"]`` and
``info["teleop_action"]``. Actions ``[*B, 4]``: the tool's displacement in ``[-1, 1]`` (x
0.025 m) and the gripper in ``[0, 2]`` (above 1 closes, below opens, 1 leaves it).

A person's takeover through gym-hil's own input layer (``inputs="keyboard"`` or
``"gamepad"``: gym-hil replaces the action inside its step) counts as the library's: on the
steps where :data:`TAKEOVER` is set, :class:`PandaPickEnv` writes the teleoperated action as
the step's ``"action"`` and ``("teacher", "action")``, and marks the step as the teacher's
(``("teacher", "queried")``, ``("mix", "source")`` 0, ``("teacher", "uncertainty")`` 0,
``("next", "teacher", "in_control")``), so the trainer tallies it as an intervention and
aggregates it as a label, as for the library's own human teacher
(:class:`~torchrl_upms.human.HumanTeacher`, which takes the keyboard through
:data:`~torchrl_upms.human.keyboard.PANDA_KEYS` and
:meth:`~torchrl_upms.human.mapping.CommandMapping.panda`).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.envs import EnvBase, GymWrapper, StepCounter, TransformedEnv

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_int
from torchrl_upms.envs.gym_hil_gym import (  # noqa: F401 (re-exported)
    ACTION_DIM,
    OBS_DIM,
    WORKSPACE,
    PandaPickSignals,
)
from torchrl_upms.modules.teachers import teacher_state_primer

TAKEOVER: NestedKey = ("gym_hil", "intervention")  # bool: gym-hil's input layer took over
TELEOP_ACTION: NestedKey = ("gym_hil", "teleop_action")  # [*B, 4]: the action it executed
MAX_STEPS = 100
INPUTS = (None, "keyboard", "gamepad")


def record_takeover(tensordict: TensorDictBase) -> TensorDictBase:
    """Marks the steps gym-hil's input layer took over as the teacher's (in place; see the
    module docstring). Needs ``tensordict`` after a step (its ``"next"``); the mixing keys
    are written only where a mixing policy wrote them.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({
        ...     "action": torch.zeros(2, 4), ("teacher", "queried"): torch.zeros(2, 1, dtype=torch.bool),
        ...     ("teacher", "action"): torch.zeros(2, 4), ("mix", "source"): torch.ones(2, 1, dtype=torch.int64),
        ...     ("teacher", "uncertainty"): torch.full((2, 1), float("inf")),
        ...     ("next", "teacher", "in_control"): torch.zeros(2, 1, dtype=torch.bool),
        ...     ("next", "gym_hil", "intervention"): torch.tensor([[True], [False]]),
        ...     ("next", "gym_hil", "teleop_action"): torch.ones(2, 4),
        ... }, [2])
        >>> td = record_takeover(td)
        >>> td["teacher", "queried"].squeeze(-1), td["mix", "source"].squeeze(-1), td["action"][:, 0]
        (tensor([ True, False]), tensor([0, 1]), tensor([1., 0.]))
    """  # noqa: E501
    took = tensordict.get(keys.next_key(TAKEOVER), None)
    if took is None:
        raise KeyError(f"{keys.next_key(TAKEOVER)!r} is missing: record_takeover reads a step.")
    if not bool(took.any()):
        return tensordict
    teleop = tensordict.get(keys.next_key(TELEOP_ACTION))
    action = tensordict.get(keys.ACTION)
    tensordict.set(keys.ACTION, torch.where(took, teleop.to(action.dtype), action))
    present = set(tensordict.keys(True, True))
    if keys.TEACHER_QUERIED not in present:  # no mixing policy drove this step
        return tensordict
    teacher = tensordict.get(keys.TEACHER_ACTION)
    tensordict.set(keys.TEACHER_ACTION, torch.where(took, teleop.to(teacher.dtype), teacher))
    tensordict.set(keys.TEACHER_QUERIED, tensordict.get(keys.TEACHER_QUERIED) | took)
    source = tensordict.get(keys.MIX_SOURCE)
    tensordict.set(keys.MIX_SOURCE, torch.where(took, keys.SOURCE_TEACHER, source))
    u = tensordict.get(keys.TEACHER_UNCERTAINTY)
    tensordict.set(keys.TEACHER_UNCERTAINTY, torch.where(took, torch.zeros_like(u), u))
    held = keys.next_key(keys.TEACHER_IN_CONTROL)
    if held in present:
        tensordict.set(held, tensordict.get(held) | took)
    return tensordict


class PandaPickEnv(TransformedEnv):
    """A ``TransformedEnv`` whose :meth:`step` marks gym-hil's takeovers as the teacher's
    (:func:`record_takeover`): TorchRL's collectors and ``rollout`` keep the step's
    tensordict, so the trainer sees them."""

    def step(self, tensordict: TensorDictBase) -> TensorDictBase:
        return record_takeover(super().step(tensordict))


def make_panda_pick_env(
    inputs: str | Callable | None = None,
    *,
    random_cube: bool = True,
    max_steps: int = MAX_STEPS,
    seed: int | None = None,
) -> PandaPickEnv:
    """``PandaPickCube`` as a TorchRL env (batch ``[]``), with the teacher's state primer and
    a ``StepCounter`` of ``max_steps``.

    Args:
        inputs: gym-hil's input layer: ``None`` (nobody), ``"keyboard"``, ``"gamepad"``, or
            a callable wrapping gym-hil's end-effector env with one
            (:class:`~torchrl_upms.envs.gym_hil_gym.PandaPickSignals`).
        random_cube: a new cube position at every reset (else always at (0.5, 0)).
        max_steps: the episode's length at most.
        seed: seeds the cube draws.

    Examples:
        >>> env = make_panda_pick_env(seed=0)
        >>> td = env.reset()
        >>> td["observation"].shape, td["safety", "success"].dtype, td["gym_hil", "teleop_action"].shape
        (torch.Size([24]), torch.bool, torch.Size([4]))
        >>> env.rand_step(td)["next", "out_of_bounds"].shape
        torch.Size([1])
        >>> env.close()
        >>> make_panda_pick_env("joystick")
        Traceback (most recent call last):
        ...
        ValueError: inputs='joystick' is not one of (None, 'keyboard', 'gamepad') nor a callable.
    """  # noqa: E501
    if not (inputs in INPUTS or callable(inputs)):
        raise ValueError(f"inputs={inputs!r} is not one of {INPUTS} nor a callable.")
    check_bool("random_cube", random_cube)
    check_int("max_steps", max_steps, low=1)
    check_int("seed", seed, low=0, optional=True)
    base = GymWrapper(PandaPickSignals(inputs, random_cube=random_cube))
    env = PandaPickEnv(base, teacher_state_primer())
    env.append_transform(StepCounter(max_steps))
    if seed is not None:
        env.set_seed(seed)
    return env


def pick_episodes(
    act: Callable[[TensorDictBase], torch.Tensor],
    env: EnvBase,
    *,
    episodes: int,
    seed: int,
    max_steps: int = MAX_STEPS,
) -> dict[str, float]:
    """``act`` (``tensordict -> action``) alone on ``episodes`` cubes drawn from ``seed``:
    ``success_rate`` (episodes whose cube was lifted), ``violations`` (out-of-bounds steps, per
    episode) and ``steps`` (per episode).

    Examples:
        >>> from torchrl_upms.envs.gym_hil_teacher import pick_action
        >>> env = make_panda_pick_env()
        >>> pick_episodes(pick_action, env, episodes=2, seed=0)["success_rate"]
        1.0
        >>> env.close()
    """
    check_int("episodes", episodes, low=1)
    check_int("seed", seed, low=0)
    env.set_seed(seed)
    success = violations = steps = 0
    for _ in range(episodes):
        rollout = env.rollout(
            max_steps, lambda td: td.set(keys.ACTION, act(td)), break_when_any_done=True
        )
        step = rollout["next"]
        success += int(bool(step[keys.SUCCESS].any()))
        violations += int(step[keys.OUT_OF_BOUNDS].sum())
        steps += rollout.numel()
    return {
        "success_rate": success / episodes,
        "violations": violations / episodes,
        "steps": steps / episodes,
    }
