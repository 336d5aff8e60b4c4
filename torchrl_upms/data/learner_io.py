"""The final learner of a run, rebuilt without user code.

Every run with a ``checkpoint_dir`` leaves ``learner.pt`` (the learner's ``state_dict``) and
``config.json`` there (:mod:`~torchrl_upms.trainers.run_files`). :func:`load_learner` rebuilds
the net from the learner recipe of ``config.json`` (one of :data:`LEARNER_FACTORIES`, or a
factory of your own given in ``factories=``; a recipe writes it) or takes the net you give
(``learner=``, for a run made in Python without a recipe), loads the weights (``weights_only``)
and returns it in eval mode, ready for ``env.rollout``.

Examples:
    >>> import tempfile, torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms.config import TrainerConfig
    >>> from torchrl_upms.data.recipes import recipe
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> from torchrl_upms.trainers.algorithms import make_algorithm
    >>> from torchrl_upms.trainers.run_files import run_config, save_learner, write_run_config
    >>> spec = recipe("torchrl_upms.modules.models.make_state_learner", obs_dim=7)
    >>> learner, run_dir = make_state_learner(7), tempfile.mkdtemp()
    >>> settings = run_config(algorithm=make_algorithm("upms"), config=TrainerConfig(),
    ...                       learner=spec)
    >>> _ = write_run_config(run_dir, settings)
    >>> _ = save_learner(run_dir, learner)
    >>> loaded = load_learner(run_dir)
    >>> td = TensorDict({"observation": torch.randn(3, 7)}, [3])
    >>> _ = learner.eval()
    >>> torch.equal(loaded(td.clone())["learner", "action"], learner(td)["learner", "action"])
    True
    >>> loaded.training, load_learner(run_dir, learner=make_state_learner(7)).training
    (False, False)
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from torchrl_upms.checks import check_instance
from torchrl_upms.data.recipes import build
from torchrl_upms.trainers.run_files import LEARNER_FILE, read_run_spec

# The built-in learner factories a run's config.json may name.
LEARNER_FACTORIES = (
    "torchrl_upms.modules.models.make_camera_learner",
    "torchrl_upms.modules.models.make_ensemble_learner",
    "torchrl_upms.modules.models.make_state_learner",
)


def load_learner(
    run_dir: str | os.PathLike,
    *,
    learner: nn.Module | None = None,
    factories: Mapping[str, Callable[..., nn.Module]] | None = None,
    map_location: str | torch.device | None = "cpu",
) -> nn.Module:
    """The final learner of the run in ``run_dir``, weights loaded, in eval mode.

    Args:
        run_dir: the run's folder (``learner.pt``, and ``config.json`` for its recipe).
        learner: the net to load the weights into (default: rebuilt from the recipe).
        factories: learner factories of your own, by the dotted name the recipe gives.
        map_location: where the weights are loaded (``torch.load``'s).

    Raises:
        FileNotFoundError: ``config.json`` or ``learner.pt`` missing (the file named).
        ValueError: the config has no learner recipe (and no ``learner`` given), or names an
            unknown factory; ``learner.pt`` is empty, truncated or damaged, or its weights do
            not fit the learner (the file, the recipe and the mismatch named).
        pickle.UnpicklingError: ``learner.pt`` holds objects, not only tensors (not loaded).
    """
    check_instance("learner", learner, nn.Module, optional=True)
    weights = Path(run_dir) / LEARNER_FILE
    spec: Any = None
    if learner is None:
        recipe = read_run_spec(run_dir).learner  # the run spec's learner, or None
        if recipe is None:
            raise ValueError(
                f"{Path(run_dir) / 'config.json'} has no learner recipe ('learner'): the run "
                "was made without one; give the net with load_learner(run_dir, learner=...)."
            )
        spec = recipe.to_json()
    if not weights.is_file():
        raise FileNotFoundError(
            f"No {LEARNER_FILE} in {run_dir}: the run did not finish (expected {weights})."
        )
    if learner is None:
        made = f"the recipe {spec.get('factory')}({_kwargs(spec)})"
        learner = build(spec, LEARNER_FACTORIES, factories)
    else:
        made = f"the learner given ({type(learner).__name__})"
    if weights.stat().st_size == 0:
        raise ValueError(f"{weights} is empty: no weights for {made}.")
    try:
        state = torch.load(weights, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:  # objects, not only tensors: not loaded
        raise pickle.UnpicklingError(f"{weights} holds more than weights: {err}") from err
    except (EOFError, RuntimeError, OSError, ValueError) as err:
        raise ValueError(
            f"{weights} cannot be read (truncated or damaged): {type(err).__name__}: {err}"
        ) from err
    if not isinstance(state, Mapping):
        raise ValueError(f"{weights} holds a {type(state).__name__}, not a state_dict for {made}.")
    try:
        learner.load_state_dict(state)
    except RuntimeError as err:
        raise ValueError(f"{weights} does not fit {made}: {err}") from err
    return learner.eval()


def _kwargs(spec: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in dict(spec.get("kwargs") or {}).items())
