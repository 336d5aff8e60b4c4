"""What an interactive run is made of, checked and built from the trainer's arguments.

:class:`RunParts` turns :class:`~torchrl_upms.trainers.trainer.InteractiveTrainer`'s
arguments (see there) into the run's parts: the env (made from a factory and seeded where it
runs here), the algorithm and its mixing policy, the explorer, the rule's own models, the
aggregated dataset, the optimizer and loss, the logger, the evaluation schedule and the
checkpoint. Every argument is checked first, each named when of the wrong kind, before any
folder is made. The episode protocol itself is the trainer's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs import EnvBase
from torchrl.record.loggers import Logger

from torchrl_upms.checks import check_callable, check_instance
from torchrl_upms.collectors.evaluation import Evaluation
from torchrl_upms.collectors.interactive import InteractiveCollector, check_env_for_backend
from torchrl_upms.config import BackendConfig, TrainerConfig, with_overrides
from torchrl_upms.contracts import EvalMetricsFn
from torchrl_upms.fleet import FleetPolicy, FleetTeacher
from torchrl_upms.mixing.episode_models import episode_models, module_device
from torchrl_upms.modules.discrete_actions import DiscreteActions
from torchrl_upms.modules.explorers import make_explorer
from torchrl_upms.modules.reinitialise import check_reinitialisable
from torchrl_upms.record.episodes import EpisodeRecord
from torchrl_upms.record.loggers import make_logger
from torchrl_upms.trainers.aggregation import AggregatedDataset
from torchrl_upms.trainers.algorithms import make_algorithm
from torchrl_upms.trainers.demonstrations import check_demonstrations
from torchrl_upms.trainers.losses import ImitationLoss
from torchrl_upms.trainers.registry import Algorithm
from torchrl_upms.trainers.run_binding import new_run_id
from torchrl_upms.trainers.run_checkpoint import RunCheckpoint
from torchrl_upms.trainers.run_files import run_config


def check_trainer_arguments(
    env, teacher, learner, algorithm, config, backend, optimizer, logger, explorer, eval_env,
    eval_metrics, demonstrations,
) -> None:  # fmt: skip
    """:class:`InteractiveTrainer`'s arguments, each named when of the wrong kind (before any
    folder is made)."""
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


class RunParts:
    """The parts of an interactive run (the arguments: :class:`~torchrl_upms.trainers.trainer.
    InteractiveTrainer`); built once, read by the trainer's protocol."""

    def __init__(
        self,
        env: EnvBase | Callable[[], EnvBase],
        teacher: TensorDictModuleBase,
        learner: TensorDictModuleBase,
        algorithm: str | Algorithm,
        config: TrainerConfig | None = None,
        *,
        backend: BackendConfig | None = None,
        optimizer: torch.optim.Optimizer | None = None,
        logger: Logger | None = None,
        explorer: str | TensorDictModuleBase = "uniform",
        eval_env: EnvBase | None = None,
        eval_metrics: EvalMetricsFn | None = None,
        demonstrations: TensorDictBase | None = None,
        **overrides: Any,
    ) -> None:
        check_trainer_arguments(
            env, teacher, learner, algorithm, config, backend, optimizer, logger, explorer,
            eval_env, eval_metrics, demonstrations,
        )  # fmt: skip
        self.config = config = with_overrides(config, overrides)
        if config.skip_first_episode and demonstrations is None:
            raise ValueError(
                "TrainerConfig.skip_first_episode needs demonstrations to stand in for episode 0."
            )
        if config.refit == "scratch":  # every weight must be drawable anew
            check_reinitialisable(learner)
        self.backend = backend = backend or BackendConfig()
        check_env_for_backend(env, backend)
        self.algorithm = make_algorithm(algorithm) if isinstance(algorithm, str) else algorithm
        self._env_factory = env if backend.remote else None
        self.env = env if isinstance(env, EnvBase) else env()
        self._owns_env = not isinstance(env, EnvBase)  # made here: closed by close()
        if not isinstance(env, EnvBase) and not backend.remote:  # as the workers' envs are
            self.env.set_seed(config.seed)
        self.teacher, self.learner = teacher, learner
        self.evaluation = None
        if eval_env is not None:
            self.evaluation = Evaluation.from_config(eval_env, config, eval_metrics)
        self.optimizer = optimizer or torch.optim.Adagrad(learner.parameters(), lr=1e-3)
        self.loss = ImitationLoss(learner)
        spec = self.env.full_action_spec_unbatched[self.env.action_key]  # one row's action
        self.explorer = make_explorer(explorer, spec) if isinstance(explorer, str) else explorer
        # A longer warm start (config.teacher_episodes) is the rule's teacher-only schedule.
        warm = (
            {}
            if config.teacher_episodes == 1
            else {"teacher_first_episode": config.teacher_episodes}
        )
        self.policy = self.algorithm.make_policy(
            teacher,
            learner,
            self.explorer,
            observation_spec=self.env.observation_spec_unbatched,
            action_spec=spec,
            **warm,
        )
        # The logger (its folder) once the rule and its parameters are built: a refused
        # parameter leaves nothing behind.
        name = f"{self.algorithm.name}-seed{config.seed}"
        self.logger = logger or make_logger(config.logger, config.log_dir, name)
        # A fleet of teachers (M for the env's N robots): its rules hold after the rule's.
        self.fleet = teacher if isinstance(teacher, FleetTeacher) else None
        if self.fleet is not None:
            self.policy = FleetPolicy(self.policy)
        # The rule's own models (a classifier, a critic, a calibration): fitted after the
        # learner every episode, checkpointed with it.
        self.models = episode_models(self.policy)
        self.num_envs = max(1, self.env.batch_size.numel()) * backend.workers
        # Demonstrations: checked against the env's specs now, added before episode 0.
        self.demonstrations = None
        if demonstrations is not None:
            self.demonstrations = check_demonstrations(
                demonstrations,
                learner.in_keys,
                self.env.observation_spec_unbatched,
                self.env.full_action_spec_unbatched[self.env.action_key],
            )
        rows = config.episodes * config.horizon * self.num_envs
        seeded = 0 if self.demonstrations is None else len(self.demonstrations)
        self.dataset = AggregatedDataset.from_config(
            learner.in_keys, rows + seeded, self.algorithm, config, device=module_device(learner)
        )
        self.metrics: list[dict[str, Any]] = []
        self.checkpoint = self.record = None
        if config.checkpoint_dir is not None and config.record:  # every step, beside it
            self.record = make_record(self.env, self.algorithm, config, rows)
        # How the run was made: config.json, written by train() once the resume is checked.
        self.run_settings: dict[str, Any] = {}
        self.run_id = new_run_id()  # a resumed run takes its checkpoint's
        if config.checkpoint_dir is not None:
            self.run_settings = run_config(algorithm=self.algorithm, config=config, backend=backend)
            self.checkpoint = RunCheckpoint(
                config.checkpoint_dir,
                self.algorithm.name,
                learner=learner,
                optimizer=self.optimizer,
                dataset=self.dataset,
                teacher=teacher,
                models=self.models,
                envs=[None if backend.remote else self.env, eval_env],  # workers keep theirs
                record=self.record,
            )
        # Observers of the protocol (the trainer's register_*_hook) and its state.
        self.episode_hooks: list[Callable[[dict], None]] = []
        self.training_hooks: list[Callable[[int, int], None]] = []
        self.stop_requested = False
        self._collector: InteractiveCollector | None = None
