"""The one builder: a :class:`~torchrl_upms.run_spec.RunSpec` turned into a trainer.

:func:`build_trainer` makes, in this order, the learner (torch seeded with the run's seed
first: its initial weights), the training env (a factory for worker backends, each worker
making and seeding its own; else an instance here, seeded with the run's seed unless its
recipe takes a ``seed`` of its own; a person's with the teacher spec's ``person_env``), the
scripted teacher (its factory given the env's ``action_spec`` where it takes one), the
evaluation env and its metrics when the spec evaluates during the run, a person, a simulated
person or a fleet in the script's place (the command line's teaching session), the explorer,
the demonstrations' rows and the optimizer; then the run's parts
(:func:`~torchrl_upms.trainers.trainer_parts.make_parts`: the policy, the fleet's wrapper, the
dataset, the loss, the logger, the evaluation, the record, the checkpoint) and the
:class:`~torchrl_upms.trainers.trainer.InteractiveTrainer` over them, whose ``config.json`` is
the spec's (written once, when the run starts). Every factory
is one of the allowed dotted names (:data:`ENV_FACTORIES`, :data:`TEACHER_FACTORIES`,
:data:`~torchrl_upms.data.learner_io.LEARNER_FACTORIES`, or ``factories=``).

Examples:
    >>> import tempfile
    >>> from torchrl_upms.config import TrainerConfig
    >>> from torchrl_upms.run_spec import AlgorithmSpec, Recipe, RunSpec, TeacherSpec
    >>> spec = RunSpec(
    ...     algorithm=AlgorithmSpec("upms"),
    ...     env=Recipe("torchrl_upms.envs.pendulum.make_pendulum_env", {"num_envs": 2}),
    ...     learner=Recipe("torchrl_upms.modules.models.make_state_learner",
    ...                    {"obs_dim": 3, "action_dim": 1, "hidden": [8]}),
    ...     teacher=TeacherSpec(Recipe("torchrl_upms.envs.pendulum.make_pendulum_teacher",
    ...                                {"sticky": True})),
    ...     trainer=TrainerConfig(episodes=1, horizon=8, progress=False,
    ...                           log_dir=tempfile.mkdtemp()),
    ...     explorer="gaussian",
    ... )
    >>> built = build_trainer(spec)
    >>> built.trainer.algorithm.name, [type(e).__name__ for e in built.made]
    ('upms', ['TransformedEnv'])
    >>> rows = built.trainer.train()
    >>> built.close()
    >>> rows[0]["frames"]
    16
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torchrl.envs import EnvBase

from torchrl_upms._utils.locks import FolderLockedError, hold_lock
from torchrl_upms.data.learner_io import LEARNER_FACTORIES
from torchrl_upms.data.recipes import build, resolve
from torchrl_upms.data.scoring import ENV_FACTORIES, METRICS_FACTORIES, moved
from torchrl_upms.modules.explorers import EXPLORERS, make_explorer
from torchrl_upms.record.record_checksums import RecordDamagedError
from torchrl_upms.run_spec import Recipe, RunSpec
from torchrl_upms.trainers.algorithms import make_algorithm
from torchrl_upms.trainers.checkpoint import CorruptCheckpointError
from torchrl_upms.trainers.demonstration_checks import DemonstrationsError
from torchrl_upms.trainers.run_files import RunMismatchError, run_config
from torchrl_upms.trainers.trainer import InteractiveTrainer
from torchrl_upms.trainers.trainer_parts import make_parts

# The built-in teacher factories a run spec may name.
TEACHER_FACTORIES = (
    "torchrl_upms.envs.make.make_teacher",
    "torchrl_upms.envs.pendulum.make_pendulum_teacher",
    "torchrl_upms.envs.car_racing.make_car_racing_teacher",
    "torchrl_upms.envs.metadrive_expert.make_metadrive_teacher",
    "torchrl_upms.envs.lunar_lander.make_lunar_lander_teacher",
    "torchrl_upms.envs.cart_pole.make_cart_pole_teacher",
)
# The envs a run spec may name for training: the evaluation's, and MetaDrive's simulators.
TRAIN_ENV_FACTORIES = (*ENV_FACTORIES, "torchrl_upms.envs.metadrive.make_metadrive_env")


@dataclasses.dataclass
class BuiltRun:
    """A spec's trainer, and the envs made here for it (the trainer closes only those it made
    from a factory): :meth:`close` closes both."""

    spec: RunSpec
    trainer: InteractiveTrainer
    made: list[EnvBase]

    def close(self) -> None:
        """Closes the trainer and the envs made for it."""
        self.trainer.close()
        for env in self.made:
            if not env.is_closed:
                env.close()

    def train_in_folder(
        self, teaching: Any = None, *, replace: bool = False, resume: bool = False
    ) -> list[dict]:
        """Trains the run in its folder (the spec's ``trainer.checkpoint_dir``) as a command
        does; its rows.

        Under the folder's lock (a second writer is refused, naming the holder), the old run
        removed whole first with ``replace``, a folder that holds a run refused unless
        ``resume`` continues it, the ``teaching`` session (the command's person, or None)
        attached; the trainer, the session and the envs made for the run are closed whatever
        happens. A run refused before it starts raises one of :data:`REFUSED`, the file named
        and the folder as it was.

        Raises:
            ValueError: the spec has no ``checkpoint_dir``.
            RunExistsError: the folder holds a run, and neither ``resume`` nor ``replace``.
        """
        if self.spec.trainer.checkpoint_dir is None:
            raise ValueError("train_in_folder needs the spec's trainer.checkpoint_dir (None).")
        run_dir = Path(self.spec.trainer.checkpoint_dir)
        try:
            with hold_lock(run_dir, f"The run folder {run_dir}"):
                if replace and run_dir.is_dir():
                    shutil.rmtree(run_dir)  # the old run whole: nothing of it mixes with this
                elif not resume and run_dir.is_dir() and any(run_dir.iterdir()):
                    raise RunExistsError(
                        f"{run_dir} already holds a run: pass --resume (resume=True) to "
                        "continue it, or --replace (replace=True) to remove it whole and train "
                        "it anew"
                    )
                if teaching is not None:
                    teaching.attach(self.trainer)  # a person's ESC stops the run
                return self.trainer.train(resume=resume)
        finally:
            self.close()
            if teaching is not None:
                teaching.finish_run()


class RunExistsError(FileExistsError):
    """The run folder holds a run, and neither resume nor replace was asked for."""


# A run refused before it starts (the folder as it was): another writer holds the folder; a
# resumed checkpoint or record of another run, or damaged; a run in the way.
REFUSED = (
    FolderLockedError,
    RunMismatchError,
    RecordDamagedError,
    CorruptCheckpointError,
    RunExistsError,
)


def _takes(factory: Callable, name: str) -> bool:
    try:
        return name in inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return False


def make_env(
    recipe: Recipe,
    seed: int,
    *,
    factories: Mapping[str, Callable] | None = None,
    instance: bool = True,
    **overrides: Any,
) -> EnvBase | Callable[[], EnvBase]:
    """The env of ``recipe``: an instance, seeded with ``seed`` unless the recipe gives a
    ``seed`` of its own; or, with ``instance=False``, a picklable factory (the trainer or each
    worker makes and seeds it)."""
    factory = resolve(recipe.factory, TRAIN_ENV_FACTORIES, factories)
    kwargs = {**recipe.kwargs, **overrides}
    if not instance:
        return functools.partial(factory, **kwargs)
    env = factory(**kwargs)
    if "seed" not in recipe.kwargs:
        env.set_seed(seed)
    return env


def make_script(recipe: Recipe, env: Any, factories: Mapping[str, Callable] | None = None):
    """The scripted teacher of ``recipe``, given the env's unbatched action spec when its
    factory takes an ``action_spec``."""
    factory = resolve(recipe.factory, TEACHER_FACTORIES, factories)
    if not _takes(factory, "action_spec"):
        return factory(**recipe.kwargs)
    if isinstance(env, EnvBase):
        return factory(action_spec=env.action_spec_unbatched, **recipe.kwargs)
    with torch.random.fork_rng(devices=[]):  # a factory: one env for its spec, torch's RNG kept
        probe = env()
    try:
        return factory(action_spec=probe.action_spec_unbatched, **recipe.kwargs)
    finally:
        probe.close()


def build_trainer(
    spec: RunSpec,
    *,
    teaching: Any = None,
    explorers: Mapping[str, Callable] | None = None,
    factories: Mapping[str, Callable] | None = None,
    **extra: Any,
) -> BuiltRun:
    """The trainer of ``spec`` (the module's docstring).

    Args:
        spec: the run.
        teaching: the command line's teaching session (a person or a simulated person in the
            script's place, a fleet; :class:`~torchrl_upms.human.teaching.Teaching`), None: the
            script.
        explorers: an env's own explorers by name, beside the generic ones (the lane's
            ``LANE_EXPLORERS``), made for the env here.
        factories: factories of your own, by the dotted names the spec gives.
        extra: more JSON values for ``config.json`` (e.g. the command line's flags).
    """
    if spec.env is None or spec.learner is None or spec.teacher is None:
        raise ValueError("build_trainer needs a spec with env, learner and teacher recipes.")
    torch.manual_seed(spec.trainer.seed)  # the learner's initial weights
    learner = build(spec.learner.to_json(), LEARNER_FACTORIES, factories)
    made: list[EnvBase] = []
    try:
        trainer = _build(spec, learner, made, teaching, explorers, factories, extra)
    except BaseException:  # nothing made here is left open (simulators, worker processes)
        for env in made:
            if not env.is_closed:
                env.close()
        raise
    return BuiltRun(spec, trainer, made)


def _build(
    spec: RunSpec,
    learner: Any,
    made: list[EnvBase],
    teaching: Any,
    explorers: Mapping[str, Callable] | None,
    factories: Mapping[str, Callable] | None,
    extra: dict[str, Any],
) -> InteractiveTrainer:
    """:func:`build_trainer`'s parts after the learner; each env made is added to ``made``."""
    assert spec.env is not None and spec.teacher is not None  # build_trainer checked them
    seed, kind = spec.trainer.seed, spec.teacher.kind
    here = kind != "script" or not spec.backend.remote  # the env in this process
    person = spec.teacher.person_env if kind == "human" else {}
    env = make_env(spec.env, seed, factories=factories, instance=here, **person)
    if isinstance(env, EnvBase):
        made.append(env)
    script = make_script(spec.teacher.script, env, factories)
    eval_env = eval_metrics = None
    evaluation = spec.evaluation
    if evaluation is not None and evaluation.during_run:
        eval_env = build(evaluation.env.to_json(), ENV_FACTORIES, factories)
        made.append(eval_env)
        if evaluation.metrics is not None:
            metrics = moved(evaluation.metrics.to_json())
            eval_metrics = build(metrics, METRICS_FACTORIES, factories)
    teacher = script
    if spec.fleet is not None and teaching is None:
        raise ValueError("A fleet's spec needs its teaching (FleetTeaching) to build its teachers.")
    if teaching is not None:
        env, teacher = teaching.setup(spec, env, script)
    explorer: Any = spec.explorer
    if explorer not in EXPLORERS:  # an env's own (the lane's): made for the env here
        if not isinstance(env, EnvBase):
            raise ValueError(
                f"RunSpec.explorer {explorer!r} is an env's own: it is made for the env in this "
                "process (backend 'direct')."
            )
        explorer = make_explorer(explorer, env.action_spec, explorers)
    parts = make_parts(
        env,
        teacher,
        learner,
        make_algorithm(spec.algorithm.name, **spec.algorithm.params),
        spec.trainer,
        backend=spec.backend,
        optimizer=spec.optimizer.make(learner.parameters()),
        explorer=explorer,
        eval_env=eval_env,
        eval_metrics=eval_metrics,
        demonstrations=load_rows(spec, learner),
    )
    parts.run_settings = run_config(algorithm=parts.algorithm, spec=spec, **extra)  # config.json
    return InteractiveTrainer.from_parts(parts)


def load_rows(spec: RunSpec, learner: Any):
    """The spec's demonstrations as labelled rows for ``learner`` (None without any); the
    trainer checks them against the env's specs. A source that cannot be read is a
    :class:`~torchrl_upms.trainers.demonstration_checks.DemonstrationsError` (the reason)."""
    if spec.demonstrations is None:
        return None
    from torchrl_upms.data.demonstrations import load_demonstrations

    demos = spec.demonstrations
    try:
        return load_demonstrations(
            demos.path, learner.in_keys, label=demos.label, episodes=demos.episodes
        )
    except (FileNotFoundError, KeyError, ValueError, CorruptCheckpointError) as err:
        reason = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
        raise DemonstrationsError(reason) from err
