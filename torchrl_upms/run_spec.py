"""The run spec: one typed, JSON-serialisable tree that says how a run is made.

A :class:`RunSpec` (the ground floor, beside :mod:`~torchrl_upms.config`: every package may read
it) names every part of a run as data: the algorithm and its parameters, the env,
learner and scripted teacher as recipes (a factory's dotted name and its JSON keyword
arguments, :mod:`~torchrl_upms.data.recipes`), who teaches (:class:`TeacherSpec`: the script, a
person or a simulated person), the protocol (:class:`~torchrl_upms.config.TrainerConfig`), where
the envs run (:class:`~torchrl_upms.config.BackendConfig`), the optimizer, the explorer, the
evaluation, the demonstrations that seed the aggregated set and the fleet. Every node checks
its own fields when it is made (the field named in the error); :meth:`RunSpec.from_json` reads
a tree back and names the path of a bad field (``trainer.horizon``). A run's ``config.json`` is
the spec's JSON with how it was made beside it (the versions, the commit, the command, the run
id); ``load_learner``, ``torchrl-upms eval``, ``inspect`` and ``--resume`` read it back with
:func:`~torchrl_upms.trainers.run_files.read_run_spec`.

The anchors are LeRobot's configs (a dataclass tree written beside the weights) and TorchRL's
trainer configs (``torchrl.trainers.algorithms.configs``: one dataclass per part); this tree is
plain dataclasses with JSON values, no config framework.

Examples:
    >>> spec = RunSpec(
    ...     algorithm=AlgorithmSpec("upms"),
    ...     env=Recipe("torchrl_upms.envs.pendulum.make_pendulum_env", {"num_envs": 2}),
    ...     learner=Recipe("torchrl_upms.modules.models.make_state_learner",
    ...                    {"obs_dim": 3, "action_dim": 1, "hidden": (8,)}),
    ...     teacher=TeacherSpec(Recipe("torchrl_upms.envs.pendulum.make_pendulum_teacher")),
    ...     trainer=TrainerConfig(episodes=2, horizon=16),
    ... )
    >>> data = spec.to_json()
    >>> data["learner"]["kwargs"]["hidden"], data["trainer"]["episodes"]
    ([8], 2)
    >>> RunSpec.from_json(data).to_json() == data
    True
    >>> data["trainer"]["horizon"] = 0
    >>> RunSpec.from_json(data)
    Traceback (most recent call last):
    ...
    ValueError: trainer: TrainerConfig.horizon must be >= 1, got 0.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, cast

from torchrl_upms.checks import check_bool, check_choice, check_instance, check_int, check_positive
from torchrl_upms.config import BackendConfig, TrainerConfig

TEACHER_KINDS = ("script", "human", "simulated-human")
OPTIMIZERS = ("adagrad", "adam")


def _json_value(name: str, value: Any) -> Any:
    """``value`` as JSON reads it back (tuples become lists); a value JSON cannot hold is a
    TypeError naming ``name``."""
    try:
        return json.loads(json.dumps(value))
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must hold JSON values only: {err}") from None


def _json_object(name: str, value: Any) -> dict[str, Any]:
    check_instance(name, value, Mapping)
    return _json_value(name, dict(value))


def _fields(cls: type, data: Any, where: str) -> dict[str, Any]:
    """``data`` (a JSON object) as ``cls``'s keyword arguments; an unknown key is named."""
    check_instance(where or cls.__name__, data, Mapping)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(
            f"{where or cls.__name__}: unknown fields {unknown}; "
            f"{cls.__name__} has {sorted(names)}."
        )
    return dict(data)


def _at(where: str, build, *args) -> Any:
    """``build(*args)``, its error prefixed with the path ``where`` in the tree."""
    try:
        return build(*args)
    except (TypeError, ValueError) as err:
        message = str(err)
        if message.startswith(f"{where}:") or message.startswith(f"{where}."):
            raise
        raise type(err)(f"{where}: {message}") from None


class SpecNode:
    """A node of the run spec (a dataclass): its fields as JSON values and back."""

    def to_json(self) -> dict[str, Any]:
        """The node's fields as JSON values (a nested node as its own)."""
        return dataclasses.asdict(cast(Any, self))

    @classmethod
    def from_json(cls, data: Any, where: str | None = None) -> Any:
        """The node from JSON values (a mapping of its fields); a bad or unknown field is
        named with ``where``, the node's path in the tree."""
        where = where or cls.__name__
        return _at(where, lambda: cls(**_fields(cls, data, where)))


@dataclass
class Recipe(SpecNode):
    """How a part is rebuilt: ``factory(**kwargs)``, the factory by its dotted name and its
    keyword arguments as JSON values (tuples are kept as lists, as JSON reads them back).

    Examples:
        >>> Recipe("torchrl_upms.envs.make.make_env", {"obs": "state", "size": (2, 3)}).kwargs
        {'obs': 'state', 'size': [2, 3]}
        >>> Recipe("", {})
        Traceback (most recent call last):
        ...
        ValueError: Recipe.factory must name a factory (a dotted path), got ''.
    """

    factory: str
    kwargs: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_instance("Recipe.factory", self.factory, str)
        if not self.factory.strip():
            raise ValueError(
                f"Recipe.factory must name a factory (a dotted path), got {self.factory!r}."
            )
        self.kwargs = _json_object(f"Recipe.kwargs of {self.factory}", self.kwargs)

    def with_kwargs(self, **kwargs: Any) -> Recipe:
        """This recipe with some keyword arguments replaced."""
        return Recipe(self.factory, {**self.kwargs, **kwargs})


def _recipe(value: Any, where: str) -> Recipe:
    """A :class:`Recipe`, or the ``{"factory", "kwargs"}`` mapping of one."""
    return value if isinstance(value, Recipe) else Recipe.from_json(value, where)


def _optional_recipe(value: Any, where: str) -> Recipe | None:
    return None if value is None else _recipe(value, where)


def algorithm_settings(algorithm: Any) -> dict[str, Any]:
    """An :class:`~torchrl_upms.trainers.algorithms.Algorithm` as JSON data: its name and
    parameters (read back), its policy class, label rule, explorer and description (for a
    reader)."""
    cls = algorithm.policy_cls
    return {
        "name": algorithm.name,
        "policy": f"{cls.__module__}.{cls.__qualname__}",
        "params": dict(algorithm.params),
        "labels": dataclasses.asdict(algorithm.labels),
        "explorer": algorithm.explorer,
        "description": algorithm.description,
    }


@dataclass
class AlgorithmSpec(SpecNode):
    """The algorithm: a registered name and the parameters that replace its defaults
    (``make_algorithm(name, **params)``, :func:`~torchrl_upms.trainers.algorithms.make_algorithm`).
    In ``config.json`` the resolved rule is written instead (:func:`algorithm_settings`: its
    parameters, policy class, label rule, explorer and description); only ``name`` and
    ``params`` are read back."""

    name: str
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_instance("AlgorithmSpec.name", self.name, str)
        self.params = _json_object("AlgorithmSpec.params", self.params)

    @classmethod
    def from_json(cls, data: Any, where: str | None = "algorithm") -> AlgorithmSpec:
        """The name and parameters of a rule's JSON (its other fields describe it)."""
        where = where or "algorithm"
        check_instance(where, data, Mapping)
        return _at(where, lambda: cls(data.get("name"), data.get("params") or {}))


@dataclass
class EvaluationSpec(SpecNode):
    """How the learner alone is scored: ``horizon`` steps of the env ``env`` from the
    held-out starts of each of ``seeds``, the env's extras from ``metrics`` (a recipe of an
    :class:`~torchrl_upms.contracts.EvalMetricsFn`); with ``during_run`` the trainer scores
    the learner on it after every ``eval_every``-th episode, otherwise the recipe scores it once
    the run ends. ``torchrl-upms eval`` reproduces it from ``config.json``."""

    env: Recipe
    horizon: int
    seeds: list = field(default_factory=list)
    metrics: Recipe | None = None
    during_run: bool = False

    def __post_init__(self) -> None:
        self.env = _recipe(self.env, "EvaluationSpec.env")
        self.metrics = _optional_recipe(self.metrics, "EvaluationSpec.metrics")
        check_int("EvaluationSpec.horizon", self.horizon, 1)
        check_instance("EvaluationSpec.seeds", self.seeds, (list, tuple))
        if not self.seeds:
            raise ValueError("EvaluationSpec.seeds must hold one seed at least, got [].")
        for i, seed in enumerate(self.seeds):
            check_int(f"EvaluationSpec.seeds[{i}]", seed)
        self.seeds = [int(s) for s in self.seeds]
        check_bool("EvaluationSpec.during_run", self.during_run)


@dataclass
class TeacherSpec(SpecNode):
    """Who teaches: the scripted teacher ``script`` (a recipe; its factory may take the env's
    ``action_spec``, given when it is built) alone, or a person (``"human"``) or a simulated
    person (``"simulated-human"``, with the :class:`~torchrl_upms.human.flaws.HumanFlaws`
    fields ``flaws``) in its place. A person reads ``input`` (keyboard, gamepad or replay of
    ``replay``), takes over in ``takeover`` mode, sees the live view unless ``view`` is off
    (``screenshot``: where it is saved), and steers through the ``mapping`` named (the env's
    command mapping); their run's env is the spec's with ``person_env`` replacing arguments
    (one robot, drawn)."""

    script: Recipe
    kind: str = "script"
    input: str = "keyboard"
    replay: str | None = None
    takeover: str = "hold"
    view: bool = True
    screenshot: str | None = None
    flaws: dict = field(default_factory=dict)
    mapping: str | None = None
    person_env: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.script = _recipe(self.script, "TeacherSpec.script")
        check_choice("TeacherSpec.kind", self.kind, TEACHER_KINDS)
        for name in ("input", "takeover"):
            check_instance(f"TeacherSpec.{name}", getattr(self, name), str)
        for name in ("replay", "screenshot", "mapping"):
            check_instance(f"TeacherSpec.{name}", getattr(self, name), str, optional=True)
        check_bool("TeacherSpec.view", self.view)
        self.flaws = _json_object("TeacherSpec.flaws", self.flaws)
        self.person_env = _json_object("TeacherSpec.person_env", self.person_env)


@dataclass
class DemonstrationsSpec(SpecNode):
    """Labelled rows that seed the aggregated set before episode 0: a LeRobot v3.0 folder, a
    Minari dataset or a run's folder at ``path``, what becomes the label (``label``), and only
    the rows of the source episodes ``episodes`` (None: all)
    (:func:`~torchrl_upms.data.demonstrations.load_demonstrations`)."""

    path: str
    label: str = "auto"
    episodes: list | None = None

    def __post_init__(self) -> None:
        check_instance("DemonstrationsSpec.path", self.path, (str, os.PathLike))
        self.path = os.fspath(self.path)
        check_instance("DemonstrationsSpec.label", self.label, str)
        check_instance("DemonstrationsSpec.episodes", self.episodes, (list, tuple), optional=True)
        if self.episodes is not None:
            for i, episode in enumerate(self.episodes):
                check_int(f"DemonstrationsSpec.episodes[{i}]", episode)
            self.episodes = [int(e) for e in self.episodes]


@dataclass
class FleetSpec(SpecNode):
    """A fleet: ``teachers`` teachers (M) for the env's ``robots`` robots (N), attended first
    by the priority ``priority`` with ``params``; a teacher stays ``min_time`` steps (t_T) and a
    hard reset takes ``reset_time`` attended steps (t_R)
    (:class:`~torchrl_upms.fleet.teacher.FleetTeacher`)."""

    robots: int
    teachers: int = 1
    priority: str = "cur"
    params: dict = field(default_factory=dict)
    min_time: int = 5
    reset_time: int = 5

    def __post_init__(self) -> None:
        check_int("FleetSpec.robots", self.robots, 1)
        check_int("FleetSpec.teachers", self.teachers, 1, self.robots)
        check_instance("FleetSpec.priority", self.priority, str)
        self.params = _json_object("FleetSpec.params", self.params)
        check_int("FleetSpec.min_time", self.min_time, 0)
        check_int("FleetSpec.reset_time", self.reset_time, 0)


@dataclass
class OptimizerSpec(SpecNode):
    """The learner's optimizer: ``"adagrad"`` (the paper's, at 1e-3) or ``"adam"``, at ``lr``."""

    name: str = "adagrad"
    lr: float = 1e-3

    def __post_init__(self) -> None:
        check_choice("OptimizerSpec.name", self.name, OPTIMIZERS)
        check_positive("OptimizerSpec.lr", self.lr)

    def make(self, parameters):
        """The optimizer over ``parameters``."""
        import torch

        cls = torch.optim.Adam if self.name == "adam" else torch.optim.Adagrad
        return cls(parameters, lr=self.lr)


def _config(cls: type, value: Any, where: str):
    if isinstance(value, cls):
        return value
    return _at(where, lambda: cls(**_fields(cls, value, where)))


@dataclass
class RunSpec:
    """Every part of a run, as data (the module's docstring).

    Attributes:
        algorithm: the rule and its parameters.
        env: the training env's recipe (None: a run made in Python from an env instance).
        learner: the learner's recipe (``load_learner`` rebuilds it; None: made in Python).
        teacher: who teaches (None: made in Python).
        trainer: the protocol.
        backend: where the envs run.
        optimizer: the learner's optimizer.
        explorer: the explorer's name (:data:`~torchrl_upms.modules.explorers.EXPLORERS`, or an
            env's own, e.g. the lane's).
        evaluation: how the learner alone is scored (None: not at all).
        demonstrations: rows that seed the aggregated set (None: none).
        fleet: M teachers for the env's N robots (None: one teacher).
    """

    algorithm: AlgorithmSpec
    env: Recipe | None = None
    learner: Recipe | None = None
    teacher: TeacherSpec | None = None
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)
    optimizer: OptimizerSpec = field(default_factory=OptimizerSpec)
    explorer: str = "uniform"
    evaluation: EvaluationSpec | None = None
    demonstrations: DemonstrationsSpec | None = None
    fleet: FleetSpec | None = None

    def __post_init__(self) -> None:
        check_instance("RunSpec.algorithm", self.algorithm, AlgorithmSpec)
        self.env = _optional_recipe(self.env, "env")
        self.learner = _optional_recipe(self.learner, "learner")
        check_instance("RunSpec.teacher", self.teacher, TeacherSpec, optional=True)
        check_instance("RunSpec.trainer", self.trainer, TrainerConfig)
        check_instance("RunSpec.backend", self.backend, BackendConfig)
        check_instance("RunSpec.optimizer", self.optimizer, OptimizerSpec)
        check_instance("RunSpec.explorer", self.explorer, str)
        check_instance("RunSpec.evaluation", self.evaluation, EvaluationSpec, optional=True)
        check_instance(
            "RunSpec.demonstrations", self.demonstrations, DemonstrationsSpec, optional=True
        )
        check_instance("RunSpec.fleet", self.fleet, FleetSpec, optional=True)
        self.check()

    def check(self) -> None:
        """The checks across parts (each single field is checked by its node)."""
        self.trainer.check_demonstrations(self.demonstrations is not None)
        kind = None if self.teacher is None else self.teacher.kind
        if kind == "human" and self.backend.backend != "direct":
            raise ValueError("RunSpec.teacher: a person teaches in this process: backend 'direct'.")
        if self.fleet is not None and self.env is not None:
            num_envs = self.env.kwargs.get("num_envs", self.fleet.robots)
            if num_envs != self.fleet.robots:
                raise ValueError(
                    f"RunSpec.fleet.robots ({self.fleet.robots}) is the env's batch: the env "
                    f"recipe's num_envs must be {self.fleet.robots}, got {num_envs}."
                )

    @property
    def name(self) -> str:
        """The run's name: ``<algorithm>-seed<seed>`` (its folder's, its logs')."""
        return f"{self.algorithm.name}-seed{self.trainer.seed}"

    def to_json(self) -> dict[str, Any]:
        """The tree as JSON values (``config.json``'s keys)."""

        def node(value: Any) -> Any:
            return None if value is None else value.to_json()

        return {
            "algorithm": self.algorithm.to_json(),
            "trainer": dataclasses.asdict(self.trainer),
            "backend": dataclasses.asdict(self.backend),
            "learner": node(self.learner),
            "env": node(self.env),
            "evaluation": node(self.evaluation),
            "teacher": node(self.teacher),
            "optimizer": self.optimizer.to_json(),
            "explorer": self.explorer,
            "demonstrations": node(self.demonstrations),
            "fleet": node(self.fleet),
        }

    @classmethod
    def from_json(cls, data: Any) -> RunSpec:
        """The tree from JSON values (a ``config.json``; format 1 files have no teacher,
        optimizer, explorer, demonstrations or fleet); a bad field is named by its path."""
        check_instance("config", data, Mapping)

        def node(key: str, reader) -> Any:
            value = data.get(key)
            return None if value is None else reader(value, key)

        spec = cls(
            algorithm=AlgorithmSpec.from_json(data.get("algorithm") or {}),
            env=node("env", Recipe.from_json),
            learner=node("learner", Recipe.from_json),
            teacher=node("teacher", TeacherSpec.from_json),
            trainer=_config(TrainerConfig, data.get("trainer") or {}, "trainer"),
            backend=_config(BackendConfig, data.get("backend") or {}, "backend"),
            optimizer=node("optimizer", OptimizerSpec.from_json) or OptimizerSpec(),
            explorer=data.get("explorer", "uniform"),
            evaluation=node("evaluation", EvaluationSpec.from_json),
            demonstrations=node("demonstrations", DemonstrationsSpec.from_json),
            fleet=node("fleet", FleetSpec.from_json),
        )
        return spec


# What a resumed run may change: how it is shown, how fast it runs, how long it goes on; and
# the backend (the same rows from workers or from this process). The rest is its protocol.
NOT_PROTOCOL = {
    "trainer": frozenset({"episodes", "threads", "progress", "checkpoint_dir", "log_dir"}),
    "teacher": frozenset({"view", "screenshot"}),
}
READ_BACK = ("name", "params")  # the algorithm's fields read back (the others describe it)
PROTOCOL = (
    "algorithm",
    "env",
    "learner",
    "teacher",
    "trainer",
    "optimizer",
    "explorer",
    "evaluation",
    "demonstrations",
    "fleet",
)


def _leaves(value: Any, path: str):
    if isinstance(value, Mapping) and value:
        for key in value:
            yield from _leaves(value[key], f"{path}.{key}")
    else:
        yield path, value


def protocol_differences(saved: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """Where the run spec ``new`` (its JSON: a ``config.json``) changes the protocol of the
    run ``saved`` was made with: one line per field, its path, the run's value and the new one.
    A node the saved file lacks (written before the node existed) is not compared; the fields
    of :data:`NOT_PROTOCOL` may change.

    Examples:
        >>> saved = {"trainer": {"horizon": 8, "episodes": 2}, "env": {"kwargs": {"map": "a"}}}
        >>> protocol_differences(saved, {"trainer": {"horizon": 16, "episodes": 5},
        ...                              "env": {"kwargs": {"map": "a"}}})
        ['trainer.horizon: 8 -> 16']
    """
    out = []
    for node in PROTOCOL:
        if node not in saved:
            continue
        free = NOT_PROTOCOL.get(node, frozenset())
        old = dict(_leaves(saved[node], node))
        now = dict(_leaves(new.get(node), node))
        for path in sorted(old.keys() | now.keys()):
            field_name = path.split(".")[1] if "." in path else ""
            if field_name in free or (node == "algorithm" and field_name not in READ_BACK):
                continue
            if old.get(path) != now.get(path):
                out.append(f"{path}: {old.get(path)!r} -> {now.get(path)!r}")
    return out
