"""Interactive imitation-learning algorithms as data, the registry that names them, and the
built-in ones.

An :class:`Algorithm` is a mixing rule (a :class:`~torchrl_upms.mixing.base.MixPolicyBase`
subclass and the parameters that differ from its defaults), whether it needs an explorer, and
a label rule. The schedule over episodes lives in the rule (``set_episode``): every algorithm
gives episode 0 to the teacher alone (the paper's protocol, :data:`PROTOCOL`). The built-in
algorithms (the paper's Table I and the modern baselines) are each one :func:`register` call;
:func:`make_algorithm` looks one up with parameters overridden. Adding an algorithm is adding
one ``register`` call, here or in your own code.

Examples:
    >>> algo = make_algorithm("dagger", p=0.95)
    >>> algo.params["p"], algo.labels
    (0.95, LabelRule(teacher='queried', self_label=False))
    >>> make_algorithm("dagger2")
    Traceback (most recent call last):
    ...
    ValueError: Unknown algorithm 'dagger2'; known: aggrevate, dagger, dropout-dagger, ...
    >>> from torchrl_upms.mixing import RationalMixPolicy
    >>> mine = Algorithm("my-upms", RationalMixPolicy, {"k": 50.0}, description="UPMS, k = 50")
    >>> mine.params["k"], mine.labels.teacher, mine.explorer
    (50.0, 'queried', False)
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec

from torchrl_upms.mixing import (
    AggreVaTePolicy,
    BetaMixPolicy,
    CalibratedRationalMixPolicy,
    ConformalRationalMixPolicy,
    DropoutDAggerPolicy,
    EnsembleDAggerPolicy,
    LazyDAggerPolicy,
    MixPolicyBase,
    RationalMixPolicy,
    RiskRationalMixPolicy,
    SafeDAggerPolicy,
    TakeoverPolicy,
    TeacherPolicy,
    ThriftyDAggerPolicy,
)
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


# Overrides that change the label rule rather than the policy's parameters.
LABEL_OVERRIDES = ("self_label", "label_every_step")
# The order of the paper's Table I (and of our tables).
TABLE_ORDER = (
    "supervised",
    "dagger",
    "aggrevate",
    "dropout-dagger",
    "ensemble-dagger",
    "hg-dagger",
    "upms",
    "upms-ne",
    "upms-sl",
    "upms-ne-sl",
)
# The rules beyond the paper's table: the modern baselines and the calibrated UPMS.
EXTENDED_ORDER = (
    "safe-dagger",
    "lazy-dagger",
    "thrifty-dagger",
    "upms-cal",
    "upms-cal-graded",
    "upms-ne-sticky",
    "upms-sticky",
    "upms-conformal",
    "upms-conformal-rs",
    "upms-risk",
)


def algorithm_names() -> list[str]:
    """The registered names, sorted."""
    return sorted(REGISTRY)


def parse_algorithms(spec: str) -> list[str]:
    """Names from a command-line value: ``"all"`` (every registered name, sorted) or a
    comma-separated list, checked at once.

    Raises:
        ValueError: an unknown name (the known ones are listed).

    Examples:
        >>> parse_algorithms("upms,dagger")
        ['upms', 'dagger']
        >>> len(parse_algorithms("all")) >= 10
        True
    """
    names = algorithm_names() if spec == "all" else [n.strip() for n in spec.split(",")]
    names = [n for n in names if n]
    if not names:
        raise ValueError(
            f"No algorithm in {spec!r}: give a name, a comma-separated list or 'all' "
            f"(known: {', '.join(algorithm_names())})."
        )
    for name in names:
        make_algorithm(name)  # fails early, listing the known names, on a typo
    return names


def make_algorithm(name: str, **overrides) -> Algorithm:
    """The registered algorithm ``name`` with parameters overridden.

    ``self_label=True`` adds self-labels; ``label_every_step=True`` makes the teacher label
    (and so be queried on) every visited state. Other overrides are the rule's parameters.

    Raises:
        ValueError: an unknown name (the known ones are listed) or an unknown override.
    """
    if name not in REGISTRY:
        raise ValueError(f"Unknown algorithm {name!r}; known: {', '.join(algorithm_names())}.")
    algo = REGISTRY[name]
    labels = algo.labels
    if "self_label" in overrides:
        labels = replace(labels, self_label=bool(overrides.pop("self_label")))
    params = dict(algo.params)
    if overrides.pop("label_every_step", False):
        params["query"] = "every"
        labels = replace(labels, teacher="queried")
    allowed = init_params(algo.policy_cls) - {"observation_spec", "action_spec"}
    unknown = sorted(set(overrides) - allowed)
    if unknown:
        raise ValueError(
            f"Unknown parameters {unknown} for algorithm {name!r}; it takes "
            f"{sorted(allowed | set(LABEL_OVERRIDES))}."
        )
    params.update(overrides)
    return replace(algo, params=params, labels=labels)


# ---------------------------------------------------------------- the registry
# Each entry holds only what differs from its rule's defaults.
register(
    Algorithm("supervised", TeacherPolicy, description="the teacher acts and labels every step")
)
register(
    Algorithm(
        "dagger",
        BetaMixPolicy,
        description="teacher acts w.p. beta_i = p^(i-1); labels where queried",
    )
)
register(
    Algorithm(
        "aggrevate",
        AggreVaTePolicy,
        labels=LabelRule(teacher="acting"),
        explorer=True,
        description="DAgger mixing until t ~ U(0, T), the explorer at t, the teacher after",
    )
)
register(
    Algorithm(
        "dropout-dagger",
        DropoutDAggerPolicy,
        description="teacher acts where any MC-dropout variance > threshold",
    )
)
register(
    Algorithm(
        "ensemble-dagger",
        EnsembleDAggerPolicy,
        description="learner acts iff |mean - a*| <= tau and variance <= chi",
    )
)
register(
    Algorithm(
        "hg-dagger",
        TakeoverPolicy,
        labels=LabelRule(teacher="acting"),
        description="the gated teacher takes over; takeover steps are aggregated",
    )
)
register(Algorithm("upms", RationalMixPolicy, explorer=True, description="UA-RPM + UA-RS (k = 30)"))
register(Algorithm("upms-ne", RationalMixPolicy, description="UA-RPM, no exploration"))
register(
    Algorithm(
        "upms-sl",
        RationalMixPolicy,
        labels=LabelRule(self_label=True),
        explorer=True,
        description="UA-RPM + UA-RS + self-labels",
    )
)
register(
    Algorithm(
        "upms-ne-sl",
        RationalMixPolicy,
        labels=LabelRule(self_label=True),
        description="UA-RPM + self-labels",
    )
)
register(
    Algorithm(
        "upms-ne-sticky",
        RationalMixPolicy,
        {"handback": "sticky", "query": "acting"},
        description="UA-RPM; the teacher in control keeps it while its gate holds; labels "
        "where it drives",
    )
)
register(
    Algorithm(
        "upms-sticky",
        RationalMixPolicy,
        {"handback": "sticky", "query": "acting"},
        explorer=True,
        description="UA-RPM + UA-RS; the teacher in control keeps it while its gate holds; "
        "labels where it drives",
    )
)
register(
    Algorithm(
        "safe-dagger",
        SafeDAggerPolicy,
        description="teacher acts where a classifier predicts |a_L - a*| > tau (0.1)",
    )
)
register(
    Algorithm(
        "lazy-dagger",
        LazyDAggerPolicy,
        labels=LabelRule(teacher="acting"),
        description="SafeDAgger's classifier calls the teacher; the measured gap hands back; noise",
    )
)
register(
    Algorithm(
        "thrifty-dagger",
        ThriftyDAggerPolicy,
        labels=LabelRule(teacher="acting"),
        description="novelty or risk (a safety critic) call the teacher; alpha_h = 0.1",
    )
)
register(
    Algorithm(
        "upms-cal",
        CalibratedRationalMixPolicy,
        description="UA-RPM with k, eps calibrated to the learner's U_L every episode (q = 0.9)",
    )
)
register(
    Algorithm(
        "upms-cal-graded",
        CalibratedRationalMixPolicy,
        params={"graded": True},
        description="upms-cal with a graded teacher uncertainty (falls with the deviation)",
    )
)
register(
    Algorithm(
        "upms-conformal",
        ConformalRationalMixPolicy,
        {"handback": "sticky", "tau": 1.6},
        description="UA-RPM on the learner's interval calibrated online on the teacher's labels "
        "(IQT, alpha = 0.1; the teacher is called in where it reaches tau = 1.6 action units); "
        "the teacher in control keeps it while its gate holds",
    )
)
register(
    Algorithm(
        "upms-conformal-rs",
        ConformalRationalMixPolicy,
        {"handback": "sticky", "graded": True, "tau": 1.6},
        explorer=True,
        description="upms-conformal with a graded teacher uncertainty and UA-RS",
    )
)
register(
    Algorithm(
        "upms-risk",
        RiskRationalMixPolicy,
        {"handback": "sticky", "tau": 1.0},
        description="upms-conformal whose U_L also rises with a safety critic's risk of the "
        "learner's action (the teacher is called in at risk 0.5)",
    )
)
