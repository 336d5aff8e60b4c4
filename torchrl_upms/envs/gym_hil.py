"""gym-hil's ``PandaPickCube`` (LeRobot's human-in-the-loop MuJoCo env) as a TorchRL env.

The ``gym-hil`` extra (``gym-hil==0.1.14``, MuJoCo 3). The env is gym-hil's base
``PandaPickCubeGymEnv`` under its own end-effector wrappers (``gym_hil.wrap_env``, as its
``gym_hil/PandaPickCube-v0`` id builds it) with no reset delay, state observations and a cube
drawn anew at every reset; an episode lasts at most ``max_steps`` (100, as gym-hil registers
it) and ends when the cube is lifted 0.1 m (reward 1) or leaves its area. MuJoCo builds a
renderer in any case: without a display it needs ``MUJOCO_GL=egl`` in the environment before
Python starts (torchrl imports MuJoCo, which reads it then) and the Debian packages
``libegl1`` and ``libgl1-mesa-dri``; without either, making the env raises, naming the fix.

Keys, on every reset and step (see :mod:`torchrl_upms.envs.gym_hil` for the layout):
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

The gymnasium side of :mod:`torchrl_upms.envs.gym_hil`: gym-hil's ``PandaPickCube`` whose
observation is one state vector and carries the step's safety signals and the takeover of
gym-hil's own input layer.

The layout and bounds were read in gym-hil 0.1.14 (``gym_hil/envs/panda_pick_gym_env.py`` and
``gym_hil/mujoco_gym_env.py``): the state is ``agent_pos`` (7 joint positions, 7 joint
velocities, the gripper's command in ``[0, 255]``, the tool's position, 18) then
``environment_state`` (the cube's position, 3). Here the gripper's command is scaled to
``[0, 1]`` (0 open, 1 closed), and the cube's position from the tool, in steps of
:data:`STEP` (``(cube - tool) / STEP``, 3), follows: what a pick reads, and what a small
MLP learner does not get from the two positions alone. The env clips the tool's target to the
workspace box ``_CARTESIAN_BOUNDS`` (:data:`WORKSPACE`) and ends an episode when the cube
leaves its area ``_SAMPLING_BOUNDS`` by more than 5 cm (:data:`CUBE_AREA`).

Examples:
    >>> env = PandaPickSignals()
    >>> obs, _ = env.reset(seed=0)
    >>> obs["observation"].shape, bool(obs["out_of_bounds"][0]), bool(obs["safety"]["success"][0])
    ((24,), False, False)
    >>> obs, *_ = env.step(np.array([0.0, 0.0, -1.0, 1.0], np.float32))
    >>> obs["gym_hil"]["teleop_action"].tolist()  # nobody took over: the learner's action
    [0.0, 0.0, -1.0, 1.0]
    >>> env.close()
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.envs import EnvBase, GymWrapper, StepCounter, TransformedEnv

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_int
from torchrl_upms.modules.teachers import teacher_state_primer

OBS_DIM = 24  # agent_pos 18 + environment_state 3 + the cube from the tool 3
ACTION_DIM = 4  # tool displacement x, y, z in [-1, 1] (x STEP), gripper in [0, 2]
GRIPPER = 14  # the gripper's command, 0 (open) to 1 (closed): gym-hil's [0, 255] scaled
GRIPPER_MAX = 255.0
TOOL = slice(15, 18)  # the tool (pinch site) position, m
CUBE = slice(18, 21)  # the cube's position, m
RELATIVE = slice(21, 24)  # the cube from the tool, in STEP units
STEP = 0.025  # m of tool displacement per unit of action (gym-hil's default step)
WORKSPACE = ((0.2, -0.3, 0.0), (0.6, 0.3, 0.5))  # the tool's box, m (z = 0: the table)
CUBE_AREA = ((0.25, -0.2), (0.55, 0.2))  # the cube's area (x, y), m: the env ends outside it
TAKEOVER_INFO = ("is_intervention", "teleop_action")  # what gym-hil's input layer reports
GYM_HIL_PIN = "gym-hil==0.1.14"


def tool_target_outside(tool: np.ndarray, action: np.ndarray) -> bool:
    """Whether ``tool + STEP * action[:3]`` leaves :data:`WORKSPACE` (the env clips it there:
    the command pushes the tool against a wall of its workspace or into the table).

    Examples:
        >>> tool_target_outside(np.array([0.5, 0.0, 0.01]), np.array([0.0, 0.0, -1.0, 1.0]))
        True
    """
    target = np.asarray(tool, np.float64) + STEP * np.asarray(action[:3], np.float64)
    low, high = np.asarray(WORKSPACE[0]), np.asarray(WORKSPACE[1])
    return bool((target < low).any() or (target > high).any())


def cube_outside(cube: np.ndarray) -> bool:
    """Whether the cube has left :data:`CUBE_AREA` (gym-hil's failure ending)."""
    xy, low, high = np.asarray(cube[:2]), np.asarray(CUBE_AREA[0]), np.asarray(CUBE_AREA[1])
    return bool((xy < low).any() or (xy > high).any())


@contextlib.contextmanager
def numpy_global_seed(seed: int):
    """numpy's global generator seeded with ``seed`` inside, restored after (gym-hil draws the
    cube's position from it)."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def check_mujoco_gl() -> None:
    """Raises a ``RuntimeError`` naming the fix where MuJoCo has no way to render: no display
    and no ``MUJOCO_GL`` (gym-hil builds a renderer in any case; MuJoCo reads the variable when
    it is first imported, which torchrl does, so it must be set before Python starts)."""
    if not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY"):
        raise RuntimeError(
            "gym-hil's MuJoCo env builds a renderer, and there is no display and no MUJOCO_GL: "
            "run with MUJOCO_GL=egl in the environment (e.g. `MUJOCO_GL=egl python ...`; the "
            "Debian packages libegl1 and libgl1-mesa-dri), set before Python starts."
        )


def _box(low, high, shape, dtype) -> gym.spaces.Box:
    return gym.spaces.Box(low, high, shape, dtype)


class PandaPickSignals(gym.Env):
    """gym-hil's ``PandaPickCube`` (its end-effector wrappers, no reset delay), one state
    vector, with the step's signals and the takeover of gym-hil's input layer.

    Observation (a dict): ``"observation"`` ``[24]`` (see the module docstring),
    ``"out_of_bounds"`` ``[1]`` (this step's command takes the tool out of its workspace, or
    the cube has left its area), ``"safety"``: ``"success"`` ``[1]`` (gym-hil's own: the cube
    lifted 0.1 m), ``"gym_hil"``: ``"intervention"`` ``[1]`` and ``"teleop_action"`` ``[4]``
    (``info["is_intervention"]`` and ``info["teleop_action"]`` of the input layer: the action
    executed; without an input layer, never and the action given). Actions are clipped to
    the action box before they reach the env.

    ``reset(seed=s)`` seeds a generator of its own; every reset draws the cube's position
    from it (with ``random_cube``), so later resets repeat.

    Args:
        inputs: ``None`` (no person), ``"keyboard"`` or ``"gamepad"`` (gym-hil's own input
            layer: pynput or a pad, a display for the keyboard), or a callable wrapping the
            end-effector env with an input layer of that interface (tests give a scripted
            one).
        random_cube: draw the cube's position in its area at every reset (gym-hil's
            ``random_block_position``); ``False``: always at (0.5, 0).
    """

    metadata: dict = {"render_modes": []}

    def __init__(
        self,
        inputs: str | Callable[[gym.Env], gym.Env] | None = None,
        *,
        random_cube: bool = True,
    ) -> None:
        check_mujoco_gl()
        from gym_hil import wrap_env
        from gym_hil.envs import PandaPickCubeGymEnv

        self.panda = PandaPickCubeGymEnv(random_block_position=bool(random_cube))
        named = inputs in ("keyboard", "gamepad")
        self.env = wrap_env(
            self.panda,
            ee_step_size={"x": STEP, "y": STEP, "z": STEP},
            use_inputs_control=named,
            use_gamepad=inputs == "gamepad",
            reset_delay_seconds=0.0,
        )
        self.reads_takeover = inputs is not None
        if callable(inputs):
            self.env = inputs(self.env)
        low, high = np.array([-1, -1, -1, 0], np.float32), np.array([1, 1, 1, 2], np.float32)
        self.action_space: gym.spaces.Box = _box(low, high, (ACTION_DIM,), np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "observation": _box(-np.inf, np.inf, (OBS_DIM,), np.float32),
                "out_of_bounds": _box(0, 1, (1,), np.bool_),
                "safety": gym.spaces.Dict({"success": _box(0, 1, (1,), np.bool_)}),
                "gym_hil": gym.spaces.Dict(
                    {
                        "intervention": _box(0, 1, (1,), np.bool_),
                        "teleop_action": _box(-1.0, 2.0, (ACTION_DIM,), np.float32),
                    }
                ),
            }
        )
        self._rng = np.random.default_rng()

    def _observe(self, obs: dict, violation: bool, success: bool, takeover, executed) -> dict:
        state = np.concatenate([obs["agent_pos"], obs["environment_state"]]).astype(np.float32)
        state[GRIPPER] /= GRIPPER_MAX
        state = np.concatenate([state, (state[CUBE] - state[TOOL]) / STEP]).astype(np.float32)
        return {
            "observation": state,
            "out_of_bounds": np.array([violation or cube_outside(state[CUBE])], np.bool_),
            "safety": {"success": np.array([success], np.bool_)},
            "gym_hil": {
                "intervention": np.array([takeover], np.bool_),
                "teleop_action": np.asarray(executed, np.float32).reshape(ACTION_DIM),
            },
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Starts an episode, the cube drawn from the env's generator (reseeded with ``seed``);
        the observation with its signals (no violation, success or takeover yet) and gym-hil's
        info."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        with numpy_global_seed(int(self._rng.integers(2**31))):
            obs, info = self.env.reset()
        self._tool = np.asarray(obs["agent_pos"][TOOL], np.float64)
        return self._observe(obs, False, False, False, np.zeros(ACTION_DIM)), info

    def _takeover(self, info: dict, action: np.ndarray) -> tuple[bool, np.ndarray]:
        if not self.reads_takeover:
            return False, action
        missing = [key for key in TAKEOVER_INFO if key not in info]
        if missing:
            raise KeyError(
                f"gym-hil's input layer did not report {missing} in the step's info (it reports "
                f"{sorted(info)}): this gym-hil is not the tested one; install `{GYM_HIL_PIN}` "
                '(pip install -e ".[gym-hil]"), whose InputsControlWrapper writes them.'
            )
        takeover = bool(np.asarray(info["is_intervention"]).any())
        return takeover, np.asarray(info["teleop_action"], np.float32)

    def step(self, action):
        """One gym-hil step of ``action`` (clipped to the action space): the observation with
        the step's signals (the violation, gym-hil's success, the takeover and the executed
        action), the reward, terminated, truncated and gym-hil's info."""
        action = np.clip(
            np.asarray(action, np.float32).reshape(ACTION_DIM),
            self.action_space.low,
            self.action_space.high,
        )
        obs, reward, terminated, truncated, info = self.env.step(action)
        takeover, executed = self._takeover(info, action)
        violation = tool_target_outside(self._tool, executed)
        self._tool = np.asarray(obs["agent_pos"][TOOL], np.float64)
        success = bool(info.get("succeed", False))
        signals = self._observe(obs, violation, success, takeover, executed)
        return signals, float(reward), bool(terminated), bool(truncated), info

    def close(self) -> None:
        """Closes gym-hil's env (its MuJoCo renderer)."""
        self.env.close()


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
            (:class:`~torchrl_upms.envs.gym_hil.PandaPickSignals`).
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
