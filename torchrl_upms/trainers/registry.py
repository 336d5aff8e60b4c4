"""An interactive imitation-learning algorithm as data, and the registry that names them.

An :class:`Algorithm` is a mixing rule (a :class:`~torchrl_upms.mixing.base.MixPolicyBase`
subclass and the parameters that differ from its defaults), whether it needs an explorer, and
a label rule. The schedule over episodes lives in the rule (``set_episode``): every algorithm
gives episode 0 to the teacher alone (the paper's protocol, :data:`PROTOCOL`). The built-in
entries and :func:`~torchrl_upms.trainers.algorithms.make_algorithm` are in
:mod:`~torchrl_upms.trainers.algorithms`.

Examples:
    >>> from torchrl_upms.mixing import RationalMixPolicy
    >>> mine = Algorithm("my-upms", RationalMixPolicy, {"k": 50.0}, description="UPMS, k = 50")
    >>> mine.params["k"], mine.labels.teacher, mine.explorer
    (50.0, 'queried', False)
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec

from torchrl_upms.mixing import MixPolicyBase
from torchrl_upms.trainers.aggregation import LabelRule

# The interactive protocol's setting of every rule: episode 0 is the teacher's alone.
PROTOCOL = {"teacher_first_episode": True}


@dataclass(frozen=True)
class Algorithm:
    """A named interactive-learning algorithm.

    Attributes:
        name: the registry name.
        policy_cls: the mixing rule.
        params: keyword arguments of ``policy_cls``.
        labels: what is aggregated.
        explorer: whether the rule uses an explorer.
        description: one line for tables and ``--help``.
    """

    name: str
    policy_cls: type[MixPolicyBase]
    params: Mapping[str, Any] = field(default_factory=dict)
    labels: LabelRule = LabelRule()
    explorer: bool = False
    description: str = ""

    @property
    def needs_env_specs(self) -> bool:
        """Whether the rule sizes its models from the env's specs (a rule taking
        ``observation_spec``: SafeDAgger's classifier, ThriftyDAgger's critic)."""
        return "observation_spec" in init_params(self.policy_cls)

    def make_policy(
        self,
        teacher: TensorDictModuleBase,
        learner: TensorDictModuleBase,
        explorer: TensorDictModuleBase | None = None,
        *,
        observation_spec: TensorSpec | None = None,
        action_spec: TensorSpec | None = None,
        **kwargs,
    ) -> MixPolicyBase:
        """Builds the rule's policy; ``explorer`` is required (and used) when :attr:`explorer`
        is set, and ignored otherwise. The env's unbatched ``action_spec`` reaches every rule
        (the mixing checks the learner's and the teacher's actions against it: a float head on
        a discrete spec is refused); its ``observation_spec`` the rules that need it
        (:attr:`needs_env_specs`)."""
        if self.explorer and explorer is None:
            raise ValueError(f"Algorithm {self.name!r} needs an explorer.")
        params = {**PROTOCOL, **self.params, **kwargs}
        if self.explorer:
            params["explorer"] = explorer
        if self.needs_env_specs:
            params.update(observation_spec=observation_spec, action_spec=action_spec)
        elif action_spec is not None:
            params["action_spec"] = action_spec
        return self.policy_cls(teacher, learner, **params)


REGISTRY: dict[str, Algorithm] = {}


def init_params(cls: type) -> set[str]:
    """The keyword parameters of ``cls`` and of every base's ``__init__``."""
    names: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" in vars(klass):
            names |= set(inspect.signature(vars(klass)["__init__"]).parameters)
    return names - {"self", "teacher", "learner", "explorer", "kwargs"}


def register(algorithm: Algorithm) -> Algorithm:
    """Adds ``algorithm`` to the registry (its name must be new)."""
    if algorithm.name in REGISTRY:
        raise ValueError(f"Algorithm {algorithm.name!r} is already registered.")
    REGISTRY[algorithm.name] = algorithm
    return algorithm
