"""gymnasium's LunarLander (discrete and continuous) with gymnasium's own ``heuristic`` as the
teacher, its crash as the safety violation and its landing as the success.

* The env: ``LunarLander-v3`` (``continuous=False``: 4 actions, TorchRL's ``OneHot`` spec by
  default, a ``Categorical`` index with ``categorical_action_encoding=True``; ``True``: a
  ``[main, lateral]`` throttle in ``[-1, 1]``). ``num_envs > 1`` is gymnasium's synchronous
  vector env (same-step autoreset), robot ``i`` seeded ``seed + i``.
* ``"out_of_bounds"``: the crash, the step on which gymnasium ends the episode with reward
  -100 (``game_over``: the body touched the ground, or ``|x| >= 1``: off the screen);
  ``("safety", "success")``: the landing, the step on which it ends it with +100 (the lander
  at rest). Both come from the step's reward and ``terminated``
  (:class:`~torchrl_upms.envs.step_flags.StepFlags`).
* The teacher: ``gymnasium.envs.box2d.lunar_lander.heuristic``, called on each row it is
  asked for (gymnasium's function takes one state; the vector env steps its landers one by one
  as well). A :class:`~torchrl_upms.modules.teachers.GatedTeacher` that attends where a crash
  is near (the gate, designed here): tilted beyond 0.4 rad, spinning faster than 0.5 (the
  observation's angular speed), beyond ``|x| > 0.8`` (the episode ends at 1), or falling
  faster than 0.5 below ``y < 0.4`` (both in the observation's units). On the heuristic's own
  states it fires on 7% (discrete) and 2% (continuous) of them; on a uniformly random policy's
  on 36-38% (20 episodes each, seeds 0-19 and 100-119).

Reproducibility: gymnasium's LunarLander keeps one Box2D world per env and only replaces its
bodies at a reset, so the world's contact order carries over from episode to episode: the same
seed replays the same episode on a fresh env, not always on one that has flown before (seen
here: one learner scored -189.2 on a fresh 10-lander env and -195.7 on the same env again).
Evaluate on a fresh env (the recipe makes one per evaluation, as ``torchrl-upms eval`` does).

Examples:
    >>> env = make_lunar_lander_env()
    >>> env.action_spec.shape, env.action_spec.dtype
    (torch.Size([4]), torch.int64)
    >>> td = make_lunar_lander_teacher(env.action_spec)(env.reset())
    >>> int(td["teacher", "action"].sum())  # one-hot: one of the 4 actions
    1
"""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import TensorSpec
from torchrl.envs import GymEnv, GymWrapper, TransformedEnv

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_instance, check_int
from torchrl_upms.envs.step_flags import StepFlags
from torchrl_upms.modules.discrete_actions import DiscreteActions
from torchrl_upms.modules.teachers import GatedTeacher, with_teacher_state

ENV_ID = "LunarLander-v3"
CRASH_REWARD = -100.0  # gymnasium sets the reward to exactly this on a crash
LANDED_REWARD = 100.0  # ... and to this when the lander comes to rest
GATE_ANGLE = 0.4  # rad
GATE_SPIN = 0.5  # the observation's angular speed
GATE_X = 0.8  # |x| (the episode ends at 1)
GATE_LOW = 0.4  # y below which a fast descent is dangerous
GATE_FALL = 0.5  # downward speed (observation units) beyond which it is


def crashed(step: TensorDictBase) -> torch.Tensor:
    """The step ended its episode with a crash (reward -100, terminated)."""
    return step.get(keys.TERMINATED) & (step.get(keys.REWARD) == CRASH_REWARD)


def landed(step: TensorDictBase) -> torch.Tensor:
    """The step ended its episode with a landing (reward +100: the lander at rest)."""
    return step.get(keys.TERMINATED) & (step.get(keys.REWARD) == LANDED_REWARD)


def lunar_lander_flags() -> StepFlags:
    """The crash as ``"out_of_bounds"``, the landing as ``("safety", "success")``."""
    return StepFlags({keys.OUT_OF_BOUNDS: crashed, keys.SUCCESS: landed})


def make_lunar_lander_base(
    num_envs: int = 1, continuous: bool = False, categorical_action_encoding: bool = False
) -> GymEnv | GymWrapper:
    """``LunarLander-v3`` as TorchRL's gymnasium wrapper (a vector env for ``num_envs > 1``)."""
    check_int("num_envs", num_envs, low=1)
    check_bool("continuous", continuous)
    check_bool("categorical_action_encoding", categorical_action_encoding)
    encoding = {"categorical_action_encoding": categorical_action_encoding}
    if num_envs == 1:
        return GymEnv(ENV_ID, continuous=continuous, **encoding)
    vector = gym.make_vec(
        ENV_ID,
        num_envs=num_envs,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
        continuous=continuous,
    )
    return GymWrapper(vector, **encoding)


def make_lunar_lander_env(
    num_envs: int = 1, continuous: bool = False, categorical_action_encoding: bool = False
) -> TransformedEnv:
    """:func:`make_lunar_lander_base` with the crash and landing flags and the teacher's state
    (a module-level factory: process and Ray workers can make it)."""
    env = TransformedEnv(
        make_lunar_lander_base(num_envs, continuous, categorical_action_encoding),
        lunar_lander_flags(),
    )
    return with_teacher_state(env)


def lunar_lander_gate(tensordict: TensorDictBase) -> torch.Tensor:
    """Bool ``[*B, 1]``: a crash is near (see the module docstring)."""
    return lunar_lander_gate_ratio(tensordict) >= 1.0


def lunar_lander_gate_ratio(tensordict: TensorDictBase) -> torch.Tensor:
    """``[*B, 1]``: how far toward the gate (1 at it), the largest of its four parts."""
    obs = tensordict.get(keys.OBSERVATION)
    x, y, vy = obs[..., 0:1], obs[..., 1:2], obs[..., 3:4]
    angle, spin = obs[..., 4:5], obs[..., 5:6]
    falling = torch.where(y < GATE_LOW, (-vy).clamp_min(0) / GATE_FALL, torch.zeros_like(vy))
    parts = [angle.abs() / GATE_ANGLE, spin.abs() / GATE_SPIN, x.abs() / GATE_X, falling]
    return torch.stack(parts, 0).amax(0)


class HeuristicAction:
    """gymnasium's ``heuristic`` on every row of ``("observation")``, in the spec's encoding."""

    def __init__(self, action_spec: TensorSpec) -> None:
        check_instance("action_spec", action_spec, TensorSpec)
        self.discrete = DiscreteActions.from_spec(action_spec)
        self.spec = action_spec
        continuous = self.discrete is None
        # heuristic(env, s) reads only env.unwrapped.continuous
        self.env = SimpleNamespace(unwrapped=SimpleNamespace(continuous=continuous))

    def __call__(self, tensordict: TensorDictBase) -> torch.Tensor:
        # gymnasium's box2d module imports Box2D (the box2d extra): only when it is asked
        from gymnasium.envs.box2d.lunar_lander import heuristic

        obs = tensordict.get(keys.OBSERVATION)
        rows = obs.reshape(-1, obs.shape[-1]).detach().cpu().numpy().astype(np.float64)
        actions = np.array([heuristic(self.env, row) for row in rows])
        batch = obs.shape[:-1]
        if self.discrete is None:
            out = torch.as_tensor(actions, dtype=torch.float32).reshape(*batch, -1)
            return out.clamp(-1.0, 1.0).to(obs.device)
        index = torch.as_tensor(actions, dtype=torch.long).reshape(batch)
        return self.discrete.encode(index).to(obs.device)


def make_lunar_lander_teacher(
    action_spec: TensorSpec, *, sticky: bool = False, always: bool = False
) -> GatedTeacher:
    """gymnasium's heuristic, gated where a crash is near (the module docstring); its actions in
    ``action_spec``'s encoding (discrete or continuous)."""
    return GatedTeacher(
        HeuristicAction(action_spec),
        lunar_lander_gate,
        sticky=sticky,
        always=always,
        in_keys=[keys.OBSERVATION],
        ratio=lunar_lander_gate_ratio,
    )
