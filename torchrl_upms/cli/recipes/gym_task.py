"""A gymnasium task as a training recipe: what a task names (its env and teacher factories, its
protocol's defaults, its env's flags), the rest from the shared runner.

A :class:`GymTask` is data: the env factory (a module-level function, so process and Ray
workers can make it) and its env flags, the teacher factory (given the env's unbatched action
spec), the protocol's defaults. Its runs' specs train a categorical learner on a discrete action
spec (with the ``sampled`` explorer) or an MLP with MC dropout and the Gaussian explorer on a
continuous one; the teacher alone, then each learner alone, is scored on the held-out
evaluation seeds, and the summary prints them side by side.

The scores are the env's own episodes (:mod:`~torchrl_upms.collectors.episode_returns`): each
of the ``--eval-envs`` robots starts from its seed (``100000 + i``) and runs
``--eval-horizon`` steps; ``eval_episode_return`` is the mean return of the episodes that ended
in them, ``eval_success_rate`` their share that ended well (landed, balanced), and the
episodes still running at the horizon are counted apart.
"""

from __future__ import annotations

import importlib
from typing import Any

from torchrl_upms import keys
from torchrl_upms.cli.flag_types import POSITIVE_INT
from torchrl_upms.cli.training_recipe import TrainingRecipe
from torchrl_upms.collectors.evaluation import evaluate
from torchrl_upms.data.recipes import resolve
from torchrl_upms.modules.discrete_actions import DiscreteActions
from torchrl_upms.record.reports import Column, score_text
from torchrl_upms.run_spec import EvaluationSpec, Recipe

EVAL_SEED = 100_000  # the held-out evaluation starts, far from the training seeds


class GymTask(TrainingRecipe):
    """A gymnasium task's recipe (see the module docstring).

    Args:
        name: the recipe's name (``torchrl-upms train NAME``).
        doc: the recipe's ``--help`` text.
        env_factory: the dotted name of the env factory (it takes ``num_envs`` and the env
            flags' values).
        teacher_factory: the dotted name of ``teacher(action_spec, sticky=..., always=...)``.
        defaults: the protocol's defaults (``episodes``, ``horizon``, ``eval_horizon``...).
        env_flags: the env's own flags: ``(flag, dest, kwargs for add_argument)`` whose value goes
            to the env factory under ``dest``.
        hidden: the learner's hidden layers.
    """

    probe: dict | None = None  # the env's specs, once a command reads them

    def __init__(
        self,
        name: str,
        doc: str,
        env_factory: str,
        teacher_factory: str,
        defaults: dict | None = None,
        env_flags: tuple = (),
        hidden: tuple[int, ...] = (64, 64),
    ) -> None:
        self.name, self.doc, self.defaults = name, doc, dict(defaults or {})
        self.env_factory, self.teacher_factory = env_factory, teacher_factory
        self.env_flags, self.hidden = env_flags, hidden

    def make_env(self, **kwargs) -> Any:
        """The env from :attr:`env_factory` with ``kwargs``."""
        module, _, attr = self.env_factory.rpartition(".")
        return getattr(importlib.import_module(module), attr)(**kwargs)

    def add_flags(self, parser) -> None:
        parser.add_argument("--num-envs", type=POSITIVE_INT, default=1, help="envs per collector")
        parser.add_argument("--eval-envs", type=POSITIVE_INT, default=10, help="held-out seeds")
        for flag, dest, options in self.env_flags:
            parser.add_argument(flag, dest=dest, **options)

    def check(self, parser, args) -> None:
        if args.teacher != "script":  # no input mapping for these tasks' actions yet
            parser.error(
                f"--teacher {args.teacher}: the {self.name} recipe has a scripted teacher only"
            )

    def env_kwargs(self, args) -> dict:
        """The env flags' values, by the env factory's argument names."""
        return {dest: getattr(args, dest) for _, dest, _ in self.env_flags}

    def score_of(self, actor, args, action_key=keys.LEARNER_ACTION) -> dict:
        """``actor`` alone on the held-out seeds: a fresh env each time (Box2D keeps one world
        per env across resets, and its contact order carries over, so a reused env would not
        replay the same episodes)."""
        env = self.make_env(num_envs=args.eval_envs, **self.env_kwargs(args))
        try:
            horizon = args.eval_horizon or args.horizon
            return evaluate(actor, env, horizon=horizon, seed=EVAL_SEED, action_key=action_key)
        finally:
            env.close()

    def specs(self, args) -> dict:
        """The env's unbatched action spec, its discrete actions (None: continuous) and the
        observation's size, from one env."""
        probe = self.make_env(num_envs=1, **self.env_kwargs(args))
        spec = probe.action_spec_unbatched
        obs_dim = int(probe.observation_spec_unbatched[keys.OBSERVATION].shape[-1])
        probe.close()
        return {
            "action_spec": spec,
            "discrete": DiscreteActions.from_spec(spec),
            "obs_dim": obs_dim,
        }

    def teacher_alone(self, args, action_spec=None) -> dict:
        """The teacher, always attending, on the held-out seeds (``action_spec``: the env's
        unbatched one, read from an env when not given)."""
        factory = resolve(self.teacher_factory, (self.teacher_factory,))
        if action_spec is None:
            action_spec = self.specs(args)["action_spec"]
        return self.score_of(factory(action_spec, always=True), args, keys.TEACHER_ACTION)

    def probe_of(self, args) -> dict:
        """:meth:`specs`, read once per command (this recipe's copy keeps them)."""
        if self.probe is None:
            self.probe = self.specs(args)
        return self.probe

    def begin(self, args, out) -> None:
        super().begin(args, out)
        self.teacher_score = self.teacher_alone(args, self.probe_of(args)["action_spec"])

    def spec(self, args, algorithm, seed, out):
        probe = self.probe_of(args)
        discrete, spec = probe["discrete"], probe["action_spec"]
        env = Recipe(self.env_factory, {"num_envs": args.num_envs, **self.env_kwargs(args)})
        learner = {
            "obs_dim": probe["obs_dim"],
            "hidden": list(self.hidden),
            "action_spec": None if discrete is None else discrete.to_json(),
            "action_dim": None if discrete is not None else int(spec.shape[-1]),
        }
        # sticky: once in control the teacher keeps it until the rule hands back (as Pendulum's)
        teacher = Recipe(self.teacher_factory, {"sticky": True})
        evaluation = env.with_kwargs(num_envs=args.eval_envs)
        horizon = args.eval_horizon or args.horizon
        return self.common(
            args,
            algorithm,
            seed,
            out,
            env=env,
            learner=Recipe("torchrl_upms.modules.models.make_state_learner", learner),
            teacher=self.teacher(args, teacher),
            explorer="gaussian" if discrete is None else "sampled",
            evaluation=EvaluationSpec(evaluation, horizon, [EVAL_SEED]),
        )

    def score(self, args, spec, learner) -> dict:
        return self.score_of(learner, args)

    def line(self, args, name, t) -> str:
        return (
            f"{name:>18}: {t['queries']:6d} expert queries, {t['violations']:3d} training "
            f"crashes; learner alone {score_text(t['eval_episode_return'])} per episode (success "
            f"{score_text(t['eval_success_rate'])}) vs teacher "
            f"{score_text(self.teacher_score['eval_episode_return'])}"
        )

    columns = (
        Column("expert queries", lambda t: f"{t.get('queries', '')}"),
        Column("training crashes", lambda t: f"{t.get('violations', '')}"),
        Column("learner return", lambda t: score_text(t["eval_episode_return"])),
        Column("learner success", lambda t: score_text(t["eval_success_rate"])),
    )

    def extra_rows(self, args) -> list:
        return [("teacher alone", self.teacher_score)]

    def caption(self, args, seconds) -> str:
        return (
            f"{self.name}, {args.episodes} x {args.horizon} steps x {args.num_envs} envs; the "
            f"env's own episodes on {args.eval_envs} held-out seeds, "
            f"{args.eval_horizon or args.horizon} steps each; {seconds:.0f} s"
        )
