"""Generic exploration policies for UA-RS and AggreVaTe; each writes ``("explorer", "action")``.

An env's own explorers (the authors' lane explorer) live with that env and are passed to
:func:`make_explorer` as a ``registry``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, TensorSpec

from torchrl_upms import keys
from torchrl_upms.checks import check_instance, check_int, check_real
from torchrl_upms.modules.discrete_actions import DiscreteActions, is_discrete, spec_text


def _unbatched(spec: TensorSpec, action_ndim: int) -> TensorSpec:
    while spec.ndim > action_ndim:
        spec = spec[0]
    return spec


class UniformExplorer(TensorDictModuleBase):
    """Uniformly random actions from an action spec (the library's default explorer).

    Args:
        action_spec: the env's action spec. A batched spec is reduced to one row's.
        action_ndim: the number of action dims (1 for a flat action vector).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> explorer = UniformExplorer(Bounded(-1.0, 1.0, shape=(2,)))
        >>> explorer(TensorDict({}, [5]))["explorer", "action"].shape
        torch.Size([5, 2])
    """

    in_keys: list[NestedKey] = []
    out_keys = [keys.EXPLORER_ACTION]

    def __init__(self, action_spec: TensorSpec, *, action_ndim: int = 1) -> None:
        check_instance("action_spec", action_spec, TensorSpec)
        check_int("action_ndim", action_ndim, low=1)
        super().__init__()
        self.action_spec = _unbatched(action_spec, action_ndim)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``("explorer", "action")``: a uniform draw from the action spec for every row."""
        tensordict.set(keys.EXPLORER_ACTION, self.action_spec.rand(tensordict.batch_size))
        return tensordict


class GaussianExplorer(TensorDictModuleBase):
    """Gaussian noise around another action (the learner's by default), kept in the spec.

    Args:
        action_spec: the env's action spec, used to clip (when bounded).
        sigma: the noise's standard deviation, in action units.
        in_key: the action to perturb.
        action_ndim: the number of action dims.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> explorer = GaussianExplorer(Bounded(-1.0, 1.0, shape=(2,)), sigma=0.5)
        >>> td = TensorDict({("learner", "action"): torch.zeros(3, 2)}, [3])
        >>> bool(explorer(td)["explorer", "action"].abs().le(1).all())
        True
    """

    out_keys = [keys.EXPLORER_ACTION]

    def __init__(
        self,
        action_spec: TensorSpec,
        sigma: float = 0.3,
        *,
        in_key: NestedKey = keys.LEARNER_ACTION,
        action_ndim: int = 1,
    ) -> None:
        check_instance("action_spec", action_spec, TensorSpec)
        check_real("sigma", sigma, low=0)
        check_instance("in_key", in_key, (str, tuple))
        check_int("action_ndim", action_ndim, low=1)
        if is_discrete(action_spec):
            raise ValueError(
                f"GaussianExplorer adds noise to a continuous action; the action spec is "
                f"{spec_text(action_spec)}: use the 'sampled' explorer (the learner's own "
                "probabilities) or 'uniform'."
            )
        super().__init__()
        self.action_spec = _unbatched(action_spec, action_ndim)
        self.sigma = float(sigma)
        self.in_key = in_key
        self.in_keys = [in_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``("explorer", "action")``: ``in_key``'s action plus Gaussian noise of std
        ``sigma``, clipped to a bounded spec."""
        base = tensordict.get(self.in_key)
        action = base + self.sigma * torch.randn_like(base)
        if isinstance(self.action_spec, Bounded):
            low = self.action_spec.space.low.to(action)
            high = self.action_spec.space.high.to(action)
            action = torch.maximum(torch.minimum(action, high), low)
        tensordict.set(keys.EXPLORER_ACTION, action)
        return tensordict


class SampledExplorer(TensorDictModuleBase):
    """A categorical learner's own exploration: an action drawn from its mean probabilities
    ``("learner", "probs")`` (where a greedy learner would take the most probable one).

    Args:
        action_spec: the env's discrete action spec (``Categorical`` or ``OneHot``): the draw
            is written in its encoding and dtype.
        temperature: the probabilities are raised to ``1 / temperature`` and renormalised (1:
            the learner's own; larger: flatter).
        in_key: the probabilities ``[*B, n]``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> explorer = SampledExplorer(OneHot(3, dtype=torch.int64))
        >>> td = TensorDict({("learner", "probs"): torch.tensor([[0.0, 1.0, 0.0]])}, [1])
        >>> explorer(td)["explorer", "action"].tolist()
        [[0, 1, 0]]
    """

    out_keys = [keys.EXPLORER_ACTION]

    def __init__(
        self,
        action_spec: TensorSpec,
        temperature: float = 1.0,
        *,
        in_key: NestedKey = keys.LEARNER_PROBS,
    ) -> None:
        check_instance("action_spec", action_spec, TensorSpec)
        check_real("temperature", temperature, low=0, low_open=True)
        check_instance("in_key", in_key, (str, tuple))
        if not is_discrete(action_spec):
            raise ValueError(
                f"SampledExplorer draws from a categorical learner's probabilities; the action "
                f"spec is {spec_text(action_spec)}: use 'gaussian' or 'uniform'."
            )
        super().__init__()
        self.actions = DiscreteActions(action_spec)
        self.temperature = float(temperature)
        self.in_key = in_key
        self.in_keys = [in_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``("explorer", "action")``: one draw per row from ``in_key``'s probabilities."""
        probs = tensordict.get(self.in_key)
        if self.temperature != 1.0:
            probs = probs.clamp_min(0).pow(1.0 / self.temperature)
        flat = probs.reshape(-1, probs.shape[-1])
        index = torch.multinomial(flat, 1).reshape(probs.shape[:-1])
        tensordict.set(keys.EXPLORER_ACTION, self.actions.encode(index))
        return tensordict


EXPLORERS: dict[str, Callable[[TensorSpec], TensorDictModuleBase]] = {
    "uniform": UniformExplorer,
    "gaussian": GaussianExplorer,
    "sampled": SampledExplorer,
}


def make_explorer(
    name: str,
    action_spec: TensorSpec,
    registry: Mapping[str, Callable[[TensorSpec], TensorDictModuleBase]] | None = None,
) -> TensorDictModuleBase:
    """The explorer ``name`` for ``action_spec``, from :data:`EXPLORERS` or ``registry``
    (an env's own explorers, e.g. :data:`~torchrl_upms.envs.lane.teacher.LANE_EXPLORERS`).

    Raises:
        ValueError: an unknown name (the known ones are listed).

    Examples:
        >>> from torchrl.data import Bounded
        >>> type(make_explorer("gaussian", Bounded(-1.0, 1.0, shape=(2,)))).__name__
        'GaussianExplorer'
    """
    known = {**EXPLORERS, **(registry or {})}
    if name not in known:
        raise ValueError(f"Unknown explorer {name!r}; choose one of {sorted(known)}.")
    return known[name](action_spec)
