"""Learner networks: the UPMS authors' kind of small residual CNN, an MLP, and HG-DAgger's
ensemble of MLPs.

The CNN and the MLP come wrapped in :class:`~torchrl_upms.modules.mc_dropout.MCDropoutUncertainty`
by the ``make_*_learner`` factories, the ensemble in
:class:`~torchrl_upms.modules.ensemble.EnsembleUncertainty` (:func:`make_ensemble_learner`), so
they all write ``("learner", "action")`` and ``("learner", "uncertainty")``.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any, Literal, cast

import torch
from tensordict import NestedKey
from torch import nn
from torchrl.data import TensorSpec

from torchrl_upms import keys
from torchrl_upms.checks import check_choice, check_instance, check_int, check_real, check_size
from torchrl_upms.modules.categorical_uncertainty import DEFAULT_MEASURE
from torchrl_upms.modules.discrete_actions import DiscreteActions, spec_from_json, spec_text
from torchrl_upms.modules.ensemble import EnsembleUncertainty
from torchrl_upms.modules.mc_dropout import MCDropoutUncertainty, deterministic_prefix

MC_MODES = ("head", "full")


class PerImageStandardize(nn.Module):
    """uint8 or float images ``[N, C, H, W]`` (any memory format) -> zero mean, unit variance
    per image.

    The denominator is ``max(std, 1 / sqrt(C * H * W))`` so a flat image does not blow up.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.float()
        flat = x.flatten(1)
        mean = flat.mean(-1).view(-1, 1, 1, 1)
        std = flat.std(-1, correction=0).clamp_min(flat.shape[-1] ** -0.5).view(-1, 1, 1, 1)
        return (x - mean) / std


class ResidualBlock(nn.Module):
    """Two 3x3 convs (the first with stride 2) plus a 1x1/2 conv skip; optional dropout."""

    def __init__(self, channels: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.ReLU(),
            nn.Conv2d(channels, channels, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Conv2d(channels, channels, 3, padding=1),
        )
        self.skip = nn.Conv2d(channels, channels, 1, stride=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x) + self.skip(x)


class LaneCNNTrunk(nn.Module):
    """Standardise -> 5x5/2 conv (32) -> 3x3/2 max-pool -> residual block -> flatten.

    Runs channels-last (the CPU convolution kernels' preferred layout for training): the
    input is converted, the weights stay contiguous (so TorchRL's Ray weight sync, which
    receives into them over ``torch.distributed``, can write them).
    """

    def __init__(self, channels: int = 32, dropout: float = 0.0) -> None:
        super().__init__()
        self.net = nn.Sequential(
            PerImageStandardize(),
            nn.Conv2d(3, channels, 5, stride=2, padding=2),
            nn.MaxPool2d(3, stride=2, padding=1),
            ResidualBlock(channels, dropout),
            nn.ReLU(),
        )

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """``[*B, H, W, 3]`` (TorchRL's image layout; any batch dims, or none) -> ``[*B, F]``."""
        batch = pixels.shape[:-3]
        return self.net(to_nchw(pixels)).flatten(1).reshape(*batch, -1)

    def split(self) -> tuple[ImageStem, nn.Sequential]:
        """``(stem, rest)``: the layers before the first dropout, on images, and the others
        (then a flatten) on the stem's feature maps; the same layers, shared."""
        k = len(deterministic_prefix(self.net))
        stem, rest = cast(nn.Sequential, self.net[:k]), cast(nn.Sequential, self.net[k:])
        return ImageStem(stem), nn.Sequential(*rest, nn.Flatten(1))


def to_nchw(pixels: torch.Tensor) -> torch.Tensor:
    """``[*B, H, W, C]`` images -> ``[N, C, H, W]`` in channels-last memory (no copy needed)."""
    x = pixels.reshape(-1, *pixels.shape[-3:]).permute(0, 3, 1, 2)
    return x.contiguous(memory_format=torch.channels_last)


class ImageStem(nn.Module):
    """Layers on images ``[*B, H, W, C]`` -> feature maps ``[*B, C', H', W']``."""

    def __init__(self, layers: nn.Sequential) -> None:
        super().__init__()
        self.layers = layers

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        out = self.layers(to_nchw(pixels))
        return out.reshape(*pixels.shape[:-3], *out.shape[1:])


def mlp_head(in_features: int, hidden: Sequence[int], out_features: int, dropout: float):
    """Dense layers with ReLU and dropout after each hidden layer, then a linear output."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_features, width), nn.ReLU(), nn.Dropout(dropout)]
        in_features = width
    layers.append(nn.Linear(in_features, out_features))
    return nn.Sequential(*layers)


def check_learner_args(num_samples, dropout, action_dim, in_key) -> None:
    """The factories' shared arguments, each named when wrong."""
    check_int("num_samples", num_samples, low=1)
    check_real("dropout", dropout, low=0, high=1, high_open=True)
    check_int("action_dim", action_dim, low=1, optional=True)
    check_instance("in_key", in_key, (str, tuple))


def head_width(action_dim: int | None, action_spec: TensorSpec | None) -> int:
    """The learner head's outputs: ``n`` logits for a discrete ``action_spec``, else the
    action's size (``action_dim``, or the spec's last dim, or 2 for ``(v, omega)``); a
    ``ValueError`` naming both when ``action_dim`` contradicts the spec."""
    action_spec = spec_from_json(action_spec)
    discrete = DiscreteActions.from_spec(action_spec)
    if discrete is not None:
        width, what = discrete.n, "logits"
    elif action_spec is not None:
        width, what = int(action_spec.shape[-1]) if action_spec.shape else 1, "action dims"
    else:
        return 2 if action_dim is None else int(action_dim)
    if action_dim is not None and action_dim != width:
        raise ValueError(
            f"action_dim={action_dim} contradicts action_spec {spec_text(action_spec)} "
            f"({width} {what}): give one of them."
        )
    return width


def make_camera_learner(
    camera_size: tuple[int, int] = (60, 80),
    *,
    num_samples: int = 25,
    dropout: float = 0.1,
    mc: Literal["head", "full"] = "head",
    action_dim: int | None = None,
    in_key: NestedKey = keys.PIXELS,
    action_spec: TensorSpec | None = None,
    measure: str = DEFAULT_MEASURE,
) -> MCDropoutUncertainty:
    """The authors' kind of CNN learner with MC dropout (188k parameters at 60x80).

    Args:
        camera_size: ``(H, W)`` of the input images ``[N, H, W, 3]``.
        num_samples: MC dropout samples.
        dropout: the drop probability (the authors kept 0.9, i.e. 0.1).
        mc: ``"head"`` (fast, default): dropout only in the dense head, the convolutional
            trunk runs once per image and only the head is sampled; ``"full"``: dropout also in
            the residual block (the authors' setting): every sample runs the residual block and
            the head; the stem before the first dropout (standardise, conv, pool) runs once
            per image, as it gives every sample the same value.
        action_dim: the size of the action (default: the spec's, else 2 for ``(v, omega)``).
        in_key: where the images are.
        action_spec: the env's action spec; a discrete one (``Categorical``, ``OneHot``) gives
            a categorical learner (a logits head; its action in the spec's encoding).
        measure: a categorical learner's uncertainty (mutual information by default:
            :mod:`~torchrl_upms.modules.categorical_uncertainty`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> learner = make_camera_learner(num_samples=5)
        >>> pixels = torch.randint(0, 255, (4, 60, 80, 3), dtype=torch.uint8)
        >>> td = TensorDict({"pixels": pixels}, [4])
        >>> learner(td)["learner", "uncertainty"].shape
        torch.Size([4, 1])
        >>> sum(p.numel() for p in learner.parameters())
        188034
    """
    check_choice("mc", mc, MC_MODES)
    check_size("camera_size", camera_size, low=8)
    check_learner_args(num_samples, dropout, action_dim, in_key)
    action_spec = spec_from_json(action_spec)
    width = head_width(action_dim, action_spec)
    trunk = LaneCNNTrunk(dropout=dropout if mc == "full" else 0.0)
    with torch.no_grad():
        features = trunk(torch.zeros(1, *camera_size, 3)).shape[-1]
    head = mlp_head(features, (64, 32), width, dropout)
    # dropout=0 asked for: U_L = 0 on purpose
    deterministic: dict[str, Any] = {"require_dropout": dropout > 0}
    deterministic.update(action_spec=action_spec, measure=measure)
    if mc == "head":
        return MCDropoutUncertainty(
            head, num_samples, in_keys=[in_key], trunk=trunk, **deterministic
        )
    stem, rest = trunk.split()  # the stem (no dropout) runs once per image, the rest x S
    return MCDropoutUncertainty(
        nn.Sequential(rest, head), num_samples, in_keys=[in_key], trunk=stem, **deterministic
    )


def make_state_learner(
    obs_dim: int,
    *,
    action_dim: int | None = None,
    hidden: Sequence[int] = (64, 64),
    num_samples: int = 25,
    dropout: float = 0.1,
    in_key: NestedKey = keys.OBSERVATION,
    action_spec: TensorSpec | None = None,
    measure: str = DEFAULT_MEASURE,
) -> MCDropoutUncertainty:
    """An MLP learner with MC dropout for vector observations.

    Args:
        obs_dim: the observation's size.
        action_dim: the action's size (default: the spec's, else 2 for ``(v, omega)``).
        hidden: the hidden layers' widths.
        num_samples: MC dropout samples.
        dropout: the drop probability after each hidden layer.
        in_key: where the observation is.
        action_spec: the env's action spec (or a discrete one as JSON data,
            ``DiscreteActions.to_json()``, as a run's learner recipe holds it); a discrete one
            (``Categorical``, ``OneHot``) gives a categorical learner: ``n`` logits, its action
            the most probable one in the spec's encoding, ``U_L`` the samples' mutual
            information (``measure``, in ``[0, log n]``).
        measure: a categorical learner's uncertainty
            (:mod:`~torchrl_upms.modules.categorical_uncertainty`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> learner = make_state_learner(7)
        >>> learner(TensorDict({"observation": torch.randn(3, 7)}, [3]))["learner", "action"].shape
        torch.Size([3, 2])
        >>> categorical = make_state_learner(8, action_spec=OneHot(4, dtype=torch.int64))
        >>> td = categorical(TensorDict({"observation": torch.randn(3, 8)}, [3]))
        >>> td["learner", "action"].dtype, td["learner", "action"].sum(-1).tolist()
        (torch.int64, [1, 1, 1])
        >>> bool((td["learner", "uncertainty"] <= torch.log(torch.tensor(4.0))).all())
        True
    """
    check_int("obs_dim", obs_dim, low=1)
    check_instance("hidden", hidden, (list, tuple))
    for i, width in enumerate(hidden):
        check_int(f"hidden[{i}]", width, low=1)
    check_learner_args(num_samples, dropout, action_dim, in_key)
    action_spec = spec_from_json(action_spec)
    head = mlp_head(obs_dim, hidden, head_width(action_dim, action_spec), dropout)
    return MCDropoutUncertainty(
        head,
        num_samples,
        in_keys=[in_key],
        require_dropout=dropout > 0,
        action_spec=action_spec,
        measure=measure,
    )


class XavierMLP(nn.Module):
    """An MLP as HACO's HG-DAgger builds each ensemble member (``haco/algo/HG_Dagger/model.py``
    lines 7-26 at 16aa2b3): ReLU hidden layers with Xavier-uniform weights, then a linear
    output with PyTorch's default initialisation; :meth:`reset_parameters` draws them anew
    the same way (a refit from scratch).

    Args:
        in_features: the input's size.
        hidden: the hidden layers' widths.
        out_features: the output's size.

    Examples:
        >>> net = XavierMLP(4, (8, 8), 2)
        >>> net(torch.randn(3, 4)).shape
        torch.Size([3, 2])
    """

    def __init__(self, in_features: int, hidden: Sequence[int], out_features: int) -> None:
        super().__init__()
        widths = [in_features, *hidden]
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(widths))
        self.output = nn.Linear(widths[-1], out_features)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """New weights: Xavier-uniform hidden weights, PyTorch's default elsewhere."""
        for layer in cast(Sequence[nn.Linear], self.hidden):
            layer.reset_parameters()
            nn.init.xavier_uniform_(layer.weight)
        self.output.reset_parameters()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.hidden:
            x = torch.relu(layer(x))
        return self.output(x)


def make_ensemble_learner(
    obs_dim: int,
    *,
    action_dim: int | None = None,
    hidden: Sequence[int] = (256, 256),
    members: int = 5,
    in_key: NestedKey = keys.OBSERVATION,
    action_spec: TensorSpec | None = None,
    measure: str = DEFAULT_MEASURE,
) -> EnsembleUncertainty:
    """HG-DAgger's learner: an ensemble of ``members`` MLPs (:class:`XavierMLP`), acting by
    their mean action, its uncertainty their disagreement (HACO's ``Ensemble``,
    ``haco/algo/HG_Dagger/model.py`` lines 29-59 at 16aa2b3: 5 nets of 256 x 256; Kelly et al.
    2019 gate on the same spread). The members run in one ``vmap``
    (:class:`~torchrl_upms.modules.ensemble.EnsembleUncertainty`); trained by
    :class:`~torchrl_upms.trainers.losses.ImitationLoss`, each member on every minibatch.

    Args:
        obs_dim: the observation's size.
        action_dim: the action's size (default: the spec's, else 2).
        hidden: the hidden layers' widths.
        members: the ensemble's size (at least 2).
        in_key: where the observation is.
        action_spec: the env's action spec (a discrete one: a categorical learner, as in
            :func:`make_state_learner`).
        measure: a categorical learner's uncertainty.

    Examples:
        >>> from tensordict import TensorDict
        >>> learner = make_ensemble_learner(7, hidden=(16, 16), members=3)
        >>> td = learner(TensorDict({"observation": torch.randn(4, 7)}, [4]))
        >>> td["learner", "action"].shape, learner.num_members
        (torch.Size([4, 2]), 3)
    """
    check_int("obs_dim", obs_dim, low=1)
    check_instance("hidden", hidden, (list, tuple))
    for i, width in enumerate(hidden):
        check_int(f"hidden[{i}]", width, low=1)
    check_int("members", members, low=2)
    check_learner_args(1, 0.0, action_dim, in_key)
    action_spec = spec_from_json(action_spec)
    width = head_width(action_dim, action_spec)
    nets = [XavierMLP(obs_dim, hidden, width) for _ in range(members)]
    return EnsembleUncertainty(nets, in_keys=[in_key], action_spec=action_spec, measure=measure)
