"""The parts a run is made of, and the one place they are made from the trainer's arguments.

:class:`TrainerParts` holds every built part of a run: the env (stepped here, or read for its
specs beside the workers, whose factory it keeps), the teacher and learner, the algorithm, its
explorer and mixing policy (a fleet's wrapper where the teacher is a
:class:`~torchrl_upms.fleet.teacher.FleetTeacher`), the rule's own models, the aggregated
dataset, the loss and optimizer, the logger, the evaluation, the episode record, the
checkpoint, the demonstrations' rows and the settings ``config.json`` will hold.
:func:`make_parts` builds them from the convenience arguments of
:class:`~torchrl_upms.trainers.trainer.InteractiveTrainer`, every argument checked first (each
named when of the wrong kind, before any folder is made);
:meth:`InteractiveTrainer.from_parts <torchrl_upms.trainers.trainer.InteractiveTrainer.from_parts>`
runs the protocol over parts built here or replaced by you (another logger, another
evaluation), as TorchRL's ``Trainer`` runs over its collector, loss and optimizer.

Examples:
    >>> import tempfile
    >>> from torchrl_upms.envs import LaneFollowingEnv, PurePursuitTeacher, with_teacher_state
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> env = with_teacher_state(LaneFollowingEnv(num_envs=2, obs="state", seed=0))
    >>> parts = make_parts(env, PurePursuitTeacher(), make_state_learner(7), "upms",
    ...                    episodes=1, horizon=16, log_dir=tempfile.mkdtemp(), progress=False)
    >>> type(parts.policy).__name__, type(parts.optimizer).__name__, parts.num_envs
    ('RationalMixPolicy', 'Adagrad', 2)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, cast

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs import EnvBase
from torchrl.record.loggers import Logger

from torchrl_upms.checks import check_callable, check_instance
from torchrl_upms.collectors.evaluation import Evaluation
from torchrl_upms.collectors.interactive import check_env_for_backend
from torchrl_upms.config import BackendConfig, TrainerConfig, with_overrides
from torchrl_upms.contracts import EvalMetricsFn
from torchrl_upms.fleet import FleetPolicy, FleetTeacher
from torchrl_upms.mixing.episode_models import EpisodeModels, episode_models, module_device
from torchrl_upms.modules.discrete_actions import DiscreteActions
from torchrl_upms.modules.explorers import make_explorer
from torchrl_upms.modules.reinitialise import check_reinitialisable
from torchrl_upms.record.episodes import EpisodeRecord
from torchrl_upms.record.loggers import make_logger
from torchrl_upms.trainers.aggregation import AggregatedDataset
from torchrl_upms.trainers.algorithms import Algorithm, make_algorithm
from torchrl_upms.trainers.demonstration_checks import DemonstrationsError, check_demonstrations
from torchrl_upms.trainers.losses import ImitationLoss
from torchrl_upms.trainers.run_checkpoint import RunCheckpoint
from torchrl_upms.trainers.run_files import run_config


@dataclasses.dataclass
class TrainerParts:
    """Every built part of a run (the module's docstring).

    Attributes:
        config, backend: the protocol and where the envs run.
        env: the env stepped here, or (with workers) read for its batch size and specs.
        env_factory: the workers' factory (None: the env runs here).
        owns_env: whether the env was made from a factory here (the trainer closes it).
        teacher, learner, algorithm, explorer, policy: the rule's modules; ``policy`` wrapped
            for a fleet.
        fleet: the fleet of teachers (None: one teacher).
        models: the rule's own models, fitted after the learner every episode.
        optimizer, loss: the training phase's.
        logger: where the episodes' metrics go.
        evaluation: the learner alone on held-out starts (None: no evaluation).
        dataset: the aggregated rows.
        demonstrations: rows that join the dataset before episode 0 (None: none).
        record: every collected step (None: not recorded).
        checkpoint: the run's checkpoint (None: none).
        num_envs: the robots of every batch (the env's, times the workers).
        run_settings: what ``config.json`` will hold (empty: no run folder).
    """

    config: TrainerConfig
    backend: BackendConfig
    env: EnvBase
    env_factory: Callable[[], EnvBase] | None
    owns_env: bool
    teacher: TensorDictModuleBase
    learner: TensorDictModuleBase
    algorithm: Algorithm
    explorer: nn.Module
    policy: Any
    fleet: FleetTeacher | None
    models: EpisodeModels
    optimizer: torch.optim.Optimizer
    loss: ImitationLoss
    logger: Logger
    evaluation: Evaluation | None
    dataset: AggregatedDataset
    demonstrations: TensorDictBase | None
    record: EpisodeRecord | None
    checkpoint: RunCheckpoint | None
    num_envs: int
    run_settings: dict[str, Any]


def make_record(env: EnvBase, algorithm: Algorithm, config: TrainerConfig, rows: int):
    """The run's :class:`~torchrl_upms.record.episodes.EpisodeRecord` in
    ``<checkpoint_dir>/record`` (its ``meta.json`` names the algorithm, seed and frame rate,
    and a discrete action spec: ``DiscreteActions.to_json()``)."""
    base = getattr(env, "base_env", env)
    info = {"algorithm": algorithm.name, "seed": config.seed, "horizon": config.horizon}
    rate = getattr(base, "frame_rate", None)
    info["fps"] = float(rate) if isinstance(rate, (int, float)) else None
    discrete = DiscreteActions.from_spec(env.full_action_spec_unbatched[env.action_key])
    info["action_spec"] = None if discrete is None else discrete.to_json()  # for the exports
    path = f"{config.checkpoint_dir}/record"
    return EpisodeRecord(path, rows, label_rule=algorithm.labels, info=info)


def make_parts(
    env: EnvBase | Callable[[], EnvBase],
    teacher: TensorDictModuleBase,
    learner: TensorDictModuleBase,
    algorithm: str | Algorithm,
    config: TrainerConfig | None = None,
    *,
    backend: BackendConfig | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    logger: Logger | None = None,
    explorer: str | nn.Module = "uniform",
    eval_env: EnvBase | None = None,
    eval_metrics: EvalMetricsFn | None = None,
    demonstrations: TensorDictBase | None = None,
    **overrides: Any,
) -> TrainerParts:
    """The parts of a run from :class:`~torchrl_upms.trainers.trainer.InteractiveTrainer`'s
    arguments (see there); every argument checked first, nothing made before."""
    # Every argument of the right kind, each named, before anything is made.
    if not isinstance(env, EnvBase):
        check_callable("env (an EnvBase or a factory)", env)
    check_instance("teacher", teacher, nn.Module)
    check_instance("learner", learner, nn.Module)
    check_instance("algorithm", algorithm, (str, Algorithm))
    check_instance("config", config, TrainerConfig, optional=True)
    check_instance("backend", backend, BackendConfig, optional=True)
    check_instance("optimizer", optimizer, torch.optim.Optimizer, optional=True)
    check_instance("logger", logger, Logger, optional=True)
    check_instance("explorer", explorer, (str, nn.Module))
    check_instance("eval_env", eval_env, EnvBase, optional=True)
    check_callable("eval_metrics", eval_metrics, optional=True)
    check_instance("demonstrations", demonstrations, TensorDictBase, optional=True)
    config = with_overrides(config, overrides)
    config.check_demonstrations(demonstrations is not None)
    if config.refit == "scratch":  # every weight must be drawable anew
        check_reinitialisable(learner)
    backend = backend or BackendConfig()
    check_env_for_backend(env, backend)
    rule = make_algorithm(algorithm) if isinstance(algorithm, str) else algorithm
    local = env if isinstance(env, EnvBase) else env()
    if not isinstance(env, EnvBase) and not backend.remote:  # as the workers' envs are
        local.set_seed(config.seed)
    evaluation = None
    if eval_env is not None:  # held-out starts, far from the training seeds
        horizon = config.eval_horizon or config.horizon
        evaluation = Evaluation(
            eval_env, horizon, config.eval_seed, config.eval_every, eval_metrics
        )
    optimizer = optimizer or torch.optim.Adagrad(learner.parameters(), lr=1e-3)
    loss = ImitationLoss(learner)
    spec = local.full_action_spec_unbatched[local.action_key]  # one row's action
    explorer = make_explorer(explorer, spec) if isinstance(explorer, str) else explorer
    # A longer warm start (config.teacher_episodes) is the rule's teacher-only schedule.
    warm = (
        {} if config.teacher_episodes == 1 else {"teacher_first_episode": config.teacher_episodes}
    )
    policy = rule.make_policy(
        teacher,
        learner,
        explorer,
        observation_spec=local.observation_spec_unbatched,
        action_spec=spec,
        **warm,
    )
    # The logger (its folder) once the rule and its parameters are built: a refused
    # parameter leaves nothing behind.
    logger = logger or make_logger(config.logger, config.log_dir, f"{rule.name}-seed{config.seed}")
    # A fleet of teachers (M for the env's N robots): its rules hold after the rule's.
    fleet = teacher if isinstance(teacher, FleetTeacher) else None
    if fleet is not None:
        policy = FleetPolicy(policy)
    # The rule's own models (a classifier, a critic, a calibration): fitted after the
    # learner every episode, checkpointed with it.
    models = episode_models(policy)
    num_envs = max(1, local.batch_size.numel()) * backend.workers
    # Demonstrations: checked against the env's specs now, added before episode 0.
    rows_in = None
    if demonstrations is not None:
        try:
            rows_in = check_demonstrations(
                demonstrations, learner.in_keys, local.observation_spec_unbatched, spec
            )
        except (KeyError, ValueError) as err:  # the reason, as one line
            reason = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
            raise DemonstrationsError(reason) from err
    rows = config.episodes * config.horizon * num_envs
    memmap = config.storage == "memmap"  # under the checkpoint or log directory
    dataset = AggregatedDataset(
        learner.in_keys,
        rows + (0 if rows_in is None else len(rows_in)),
        label_rule=rule.labels,
        storage=cast(Any, config.storage),  # one of STORAGES: TrainerConfig checked it
        seed=config.seed,
        scratch_dir=f"{config.checkpoint_dir or config.log_dir}/memmap" if memmap else None,
        device=module_device(learner),
    )
    record = checkpoint = None
    if config.checkpoint_dir is not None and config.record:  # every step, beside it
        record = make_record(local, rule, config, rows)
    settings: dict[str, Any] = {}  # config.json, written by train() once a resume is checked
    if config.checkpoint_dir is not None:
        settings = run_config(algorithm=rule, config=config, backend=backend)
        checkpoint = RunCheckpoint(
            config.checkpoint_dir,
            rule.name,
            learner=learner,
            optimizer=optimizer,
            dataset=dataset,
            teacher=teacher,
            models=models,
            envs=[None if backend.remote else local, eval_env],  # workers keep theirs
            record=record,
        )
    return TrainerParts(
        config=config,
        backend=backend,
        env=local,
        env_factory=env if backend.remote and not isinstance(env, EnvBase) else None,
        owns_env=not isinstance(env, EnvBase),  # made here: closed by the trainer
        teacher=teacher,
        learner=learner,
        algorithm=rule,
        explorer=explorer,
        policy=policy,
        fleet=fleet,
        models=models,
        optimizer=optimizer,
        loss=loss,
        logger=logger,
        evaluation=evaluation,
        dataset=dataset,
        demonstrations=rows_in,
        record=record,
        checkpoint=checkpoint,
        num_envs=num_envs,
        run_settings=settings,
    )
