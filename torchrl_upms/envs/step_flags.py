"""StepFlags: bool keys a gymnasium env does not write, computed from each step's outcome.

The safety metrics read ``("next", "out_of_bounds")`` (a violation: counted per step) and the
success rates ``("next", "safety", "success")`` (an episode that ended well). A gymnasium env
says neither, but its step often tells them: LunarLander sets the reward to exactly -100 on a
crash and +100 when the lander comes to rest; CartPole terminates when the pole falls and
truncates at its time limit. :class:`StepFlags` is a TorchRL transform that writes such keys
from the step's ``next`` entries (reward, terminated, truncated, observation), ``False`` at a
reset, with their specs (``check_env_specs`` passes).

The recipe for any gymnasium env, e.g. "leaving the track is a violation"::

    from torchrl.envs import GymEnv, TransformedEnv
    from torchrl_upms import keys
    from torchrl_upms.envs.step_flags import StepFlags

    def crashed(step):  # step: the tensordict of ("next", ...) entries of one step
        return step["terminated"] & (step["reward"] <= -100)

    env = TransformedEnv(GymEnv("LunarLander-v3"), StepFlags({keys.OUT_OF_BOUNDS: crashed}))

Examples:
    >>> from torchrl.envs import GymEnv, TransformedEnv
    >>> from torchrl.envs.utils import check_env_specs
    >>> from torchrl_upms import keys
    >>> env = TransformedEnv(
    ...     GymEnv("CartPole-v1"), StepFlags({keys.OUT_OF_BOUNDS: lambda s: s["terminated"]})
    ... )
    >>> check_env_specs(env)
    >>> env.rollout(3)["next", "out_of_bounds"].shape
    torch.Size([3, 1])
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs.transforms import Transform

from torchrl_upms.checks import check_callable, check_instance

FlagFn = Callable[[TensorDictBase], torch.Tensor]


class StepFlags(Transform):
    """Writes ``key = fn(step)`` (bool ``[*B, 1]``) for every ``key, fn`` of ``flags`` on every
    step, ``False`` on a reset (see the module docstring).

    Args:
        flags: the keys to write and how: ``fn`` gets the step's ``next`` tensordict (the env's
            reward, done, terminated, truncated and observation of the step) and returns a bool
            tensor ``[*B]`` or ``[*B, 1]``.
    """

    def __init__(self, flags: Mapping[NestedKey, FlagFn]) -> None:
        check_instance("flags", flags, Mapping)
        for key, fn in flags.items():
            check_callable(f"flags[{key!r}]", fn)
        super().__init__(in_keys=[], out_keys=list(flags))
        self.flags = dict(flags)

    def _flag(self, key: NestedKey, step: TensorDictBase) -> torch.Tensor:
        value = torch.as_tensor(self.flags[key](step), device=step.device)
        batch = step.batch_size
        if value.numel() != max(1, batch.numel()):
            raise ValueError(
                f"StepFlags: the function of {key!r} gave shape {list(value.shape)}; the env's "
                f"batch is {list(batch)}, so it must give [*batch] or [*batch, 1]."
            )
        return value.reshape(*batch, 1).bool()

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        for key in self.flags:
            next_tensordict.set(key, self._flag(key, next_tensordict))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        batch = tensordict_reset.batch_size
        for key in self.flags:
            tensordict_reset.set(
                key, torch.zeros(*batch, 1, dtype=torch.bool, device=tensordict_reset.device)
            )
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Adds each flag's spec: bool ``[*B, 1]``."""
        shape = (*observation_spec.shape, 1)
        for key in self.flags:
            observation_spec[key] = Categorical(
                2, shape=shape, dtype=torch.bool, device=observation_spec.device
            )
        return observation_spec
