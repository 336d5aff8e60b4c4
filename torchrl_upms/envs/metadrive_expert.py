"""MetaDrive's built-in PPO expert as a batched torch teacher on the observation, with EGPO's gate.

The expert (``metadrive/examples/ppo_expert/``, weights ``expert_weights.npz`` in the wheel) is
an MLP 275 -> 256 -> 256 -> 4 (tanh) giving a diagonal Gaussian over the 2 actions (mean and
log std). MetaDrive's own ``expert(vehicle)`` casts a second lidar of its own sensors on every
call; the env of :func:`~torchrl_upms.envs.metadrive.make_metadrive_env` is built with those
same sensors, so its observation is the expert's input up to the expert's own correction
(entries 10 and 15 become ``1 - x``), which :class:`MetaDriveExpert` applies: the teacher reads
the observation, a batch at a time, and casts nothing.

The gate (:class:`MetaDriveExpertTeacher`) is EGPO's takeover rule, which PVP's simulated
human also uses, each with an expert of its own (EGPO: the PPO-Lag net
``egpo_utils/expert.npz``; PVP: an SB3 PPO checkpoint; neither is MetaDrive's expert used
here, so ``free_level`` gates a different Gaussian): the expert takes over where the
likelihood of the learner's action under the expert's Gaussian (the product of the two
per-action densities) is below ``1 - free_level``, with
``free_level`` 0.95. EGPO ``egpo_utils/expert_guided_env.py`` line 177 (the rule; lines
242-243 of ``egpo_utils/common.py``: the per-action normal densities) and
``training_script/train_egpo.py`` line 21 (``free_level=0.95``); PVP
``pvp/experiments/metadrive/egpo/fakehuman_env.py`` (at commit ``abd5a39``) lines 93 and
112-125 (the same, as the exp of the joint log-density). EGPO and PVP sample the expert's
action by default (EGPO line 65, PVP line 97); the label here is the expert's mean
(MetaDrive's ``deterministic=True``), clipped to the action space. EGPO executes the
expert's action only from the second consecutive gated step (``expert_guided_env.py`` lines
161 and 181-189: the takeover of a step is the gate's verdict only if the previous step was
gated too); here the expert's action is executed from the first gated step.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_real
from torchrl_upms.envs.metadrive import OBS_DIM
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.modules.teachers import GatedTeacher

WEIGHTS_FILE = ("examples", "ppo_expert", "expert_weights.npz")  # in the metadrive package
LAYERS = ("fc_1", "fc_2", "fc_out")
CORRECTED = (10, 15)  # the expert's observation correction: x -> 1 - x
FREE_LEVEL = 0.95
LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def expert_weights_path() -> Path:
    """The expert's weights file in the installed ``metadrive`` package (not imported).

    Raises:
        ImportError: MetaDrive (the ``metadrive`` extra) is not installed.
    """
    spec = importlib.util.find_spec("metadrive")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError(
            "MetaDrive's expert needs MetaDrive: pip install the metadrive extra "
            '(pip install -e ".[metadrive]").'
        )
    return Path(list(spec.submodule_search_locations)[0]).joinpath(*WEIGHTS_FILE)


class MetaDriveExpert(nn.Module):
    """The PPO expert's actor on observations ``[*B, 275]``: :meth:`gaussian` gives the mean
    and log std ``[*B, 2]``, a call the mean.

    Args:
        weights: the ``.npz`` file (``default_policy/fc_1``, ``fc_2``, ``fc_out``: kernel
            ``[in, out]`` and bias); MetaDrive's own by default.

    Examples:
        >>> expert = MetaDriveExpert()
        >>> mean, log_std = expert.gaussian(torch.zeros(4, 275))
        >>> mean.shape, log_std.shape
        (torch.Size([4, 2]), torch.Size([4, 2]))
    """

    def __init__(self, weights: str | Path | None = None) -> None:
        super().__init__()
        path = Path(weights) if weights is not None else expert_weights_path()
        if not path.is_file():
            raise ValueError(f"weights={str(path)!r} is not a file.")
        with np.load(path) as data:
            params = {name: data[name] for name in data.files}
        layers = []
        for name in LAYERS:
            kernel = params[f"default_policy/{name}/kernel"]
            layer = nn.Linear(*kernel.shape)
            with torch.no_grad():
                layer.weight.copy_(torch.from_numpy(kernel).T)
                layer.bias.copy_(torch.from_numpy(params[f"default_policy/{name}/bias"]))
            layers.append(layer)
        self.fc_1, self.fc_2, self.fc_out = layers
        if self.fc_1.in_features != OBS_DIM or self.fc_out.out_features != 4:
            raise ValueError(f"weights={str(path)!r}: expected a {OBS_DIM} -> ... -> 4 actor.")
        self.requires_grad_(False)

    @staticmethod
    def correct(observation: torch.Tensor) -> torch.Tensor:
        """The expert's observation correction (a copy: entries 10 and 15 become ``1 - x``)."""
        if observation.shape[-1] != OBS_DIM:
            raise ValueError(
                f"the observation has {observation.shape[-1]} features; MetaDrive's expert reads "
                f"{OBS_DIM}: make the env with make_metadrive_env (its sensors are the expert's)."
            )
        out = observation.float().clone()
        out[..., CORRECTED] = 1.0 - out[..., CORRECTED]
        return out

    def gaussian(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log std ``[*B, 2]`` of the expert's action at ``observation``."""
        x = torch.tanh(self.fc_1(self.correct(observation)))
        x = self.fc_out(torch.tanh(self.fc_2(x)))
        return x[..., :2], x[..., 2:]

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.gaussian(observation)[0]


def log_likelihood(action: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """``[*B, 1]``: the log-density of ``action`` under the diagonal Gaussian, summed over the
    actions (EGPO's product of the per-action densities, in logs).

    Examples:
        >>> zero = torch.zeros(1, 2)
        >>> round(float(log_likelihood(zero, zero, zero)), 4)  # two standard normals at 0
        -1.8379
    """
    z = (action - mean) * torch.exp(-log_std)
    return (-0.5 * z**2 - log_std - LOG_SQRT_2PI).sum(-1, keepdim=True)


class MetaDriveExpertTeacher(GatedTeacher):
    """MetaDrive's expert as a lazy, gated teacher: it takes over where the learner's action is
    unlikely under its Gaussian (EGPO's rule, see the module docstring).

    The gate reads the learner's action of this step (``("learner", "action")``), so the
    teacher says ``reads_learner_action = True``: the mixing policy
    (:class:`~torchrl_upms.mixing.base.MixPolicyBase`) then runs the learner before the
    teacher's uncertainty step. ``gate_ratio`` is ``(1 - free_level) / likelihood``: 1 at the
    gate, above it where the expert takes over, toward 0 as the learner agrees with it.

    Args:
        expert: the expert's actor (MetaDrive's weights by default).
        free_level: EGPO's ``free_level`` in ``[0, 1)``: the expert takes over below a
            likelihood of ``1 - free_level``.
        sticky: keep control while in control (EGPO's gate has no such hold).
        always: the expert acts everywhere (supervised learning).

    Examples:
        >>> from tensordict import TensorDict
        >>> teacher = MetaDriveExpertTeacher()
        >>> td = TensorDict({"observation": torch.full((2, 275), 0.5)}, [2])
        >>> mean = teacher.expert(td["observation"])
        >>> td["learner", "action"] = torch.stack([mean[0], mean[1] + 3.0])  # agrees, does not
        >>> teacher.uncertainty_step(td)["teacher", "uncertainty"].squeeze(-1)
        tensor([inf, 0.])
    """

    reads_learner_action = True

    def __init__(
        self,
        expert: MetaDriveExpert | None = None,
        *,
        free_level: float = FREE_LEVEL,
        sticky: bool = False,
        always: bool = False,
    ) -> None:
        check_real("free_level", free_level, low=0.0, high=1.0, high_open=True)
        check_bool("sticky", sticky)
        check_bool("always", always)
        if expert is not None and not isinstance(expert, MetaDriveExpert):
            raise TypeError(f"expert must be a MetaDriveExpert, got {type(expert).__name__}.")
        super().__init__(
            self._expert_action,
            self._takes_over,
            sticky=sticky,
            in_keys=[keys.OBSERVATION, keys.LEARNER_ACTION],
            always=always,
            ratio=self._ratio,
        )
        self.action_in_keys = [keys.OBSERVATION]  # the action step reads the observation only
        self.expert = expert if expert is not None else MetaDriveExpert()
        self.free_level = float(free_level)
        self.log_threshold = math.log(1.0 - self.free_level)

    def learner_log_likelihood(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``[*B, 1]``: the log-likelihood of the learner's action under the expert."""
        action = tensordict.get(keys.LEARNER_ACTION, None)
        if action is None:
            raise KeyError(
                f"{type(self).__name__} gates on {keys.LEARNER_ACTION!r}, which is missing: "
                "run the learner first (MixPolicyBase does, as reads_learner_action is True)."
            )
        mean, log_std = self.expert.gaussian(tensordict.get(keys.OBSERVATION))
        return log_likelihood(action.to(mean.dtype), mean, log_std)

    def _takes_over(self, tensordict: TensorDictBase) -> torch.Tensor:
        return self.learner_log_likelihood(tensordict) < self.log_threshold

    def _ratio(self, tensordict: TensorDictBase) -> torch.Tensor:
        return torch.exp(self.log_threshold - self.learner_log_likelihood(tensordict))

    def _expert_action(self, tensordict: TensorDictBase) -> torch.Tensor:
        return self.expert(tensordict.get(keys.OBSERVATION)).clamp(-1.0, 1.0)


def make_metadrive_teacher(
    *,
    free_level: float = FREE_LEVEL,
    sticky: bool = False,
    always: bool = False,
    weights: str | Path | None = None,
) -> MetaDriveExpertTeacher:
    """MetaDrive's PPO expert gated by EGPO's rule (see :class:`MetaDriveExpertTeacher`).

    Examples:
        >>> from tensordict import TensorDict
        >>> teacher = make_metadrive_teacher(always=True)
        >>> td = TensorDict({"observation": torch.rand(3, 275)}, [3])
        >>> teacher(td)["teacher", "action"].shape
        torch.Size([3, 2])
    """
    return MetaDriveExpertTeacher(
        MetaDriveExpert(weights), free_level=free_level, sticky=sticky, always=always
    )


def make_metadrive_learner(*, hidden: Sequence[int] = (256, 256), **kwargs) -> nn.Module:
    """:func:`~torchrl_upms.modules.models.make_state_learner` for the 275-d observation and
    the 2 actions (``kwargs``: its other arguments).

    Examples:
        >>> from tensordict import TensorDict
        >>> learner = make_metadrive_learner(hidden=(32,))
        >>> td = TensorDict({"observation": torch.rand(3, 275)}, [3])
        >>> learner(td)["learner", "action"].shape
        torch.Size([3, 2])
    """
    return make_state_learner(OBS_DIM, action_dim=2, hidden=hidden, **kwargs)
