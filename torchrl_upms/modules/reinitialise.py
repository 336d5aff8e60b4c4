"""Fresh weights for a learner: a training phase "from scratch" (``TrainerConfig.refit``).

HACO's HG-DAgger builds a new ensemble before every refit (``haco/run_baselines/
train_hg_dagger.py`` lines 119-120 at 16aa2b3): nothing of the last fit carries over. Here the
learner keeps its identity (the optimizer, the collector's weight sync and the checkpoint hold
its parameters) and gets new values in place, drawn from torch's global RNG, each layer by its
own ``reset_parameters`` (a module that defines one, such as
:class:`~torchrl_upms.modules.ensemble.EnsembleUncertainty`, resets its whole subtree).

Examples:
    >>> import torch
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> learner = make_state_learner(3)
    >>> before = [p.clone() for p in learner.parameters()]
    >>> _ = torch.manual_seed(0)
    >>> layers = reinitialise(learner)
    >>> layers, any(torch.equal(a, b) for a, b in zip(before, learner.parameters()))
    (3, False)
"""

from __future__ import annotations

from torch import nn


def _reset(module: nn.Module, covered: set[int], apply: bool) -> int:
    reset = getattr(module, "reset_parameters", None)
    if callable(reset):
        if apply:
            reset()
        covered.update(id(p) for p in module.parameters())
        return 1
    return sum(_reset(child, covered, apply) for child in module.children())


def reinitialise(module: nn.Module) -> int:
    """Draws new weights for every layer of ``module`` in place (the same tensors, new
    values); the number of layers reset.

    Raises:
        ValueError: a parameter that no ``reset_parameters`` covers (it would keep its trained
            value), named; nothing is reset then.
    """
    check_reinitialisable(module)
    return _reset(module, set(), apply=True)


def check_reinitialisable(module: nn.Module) -> None:
    """Raises the ``ValueError`` of :func:`reinitialise` without touching a weight (a run that
    refits from scratch checks its learner before its first step)."""
    covered: set[int] = set()
    _reset(module, covered, apply=False)
    left = [name for name, p in module.named_parameters() if id(p) not in covered]
    if left:
        raise ValueError(
            f"{type(module).__name__} cannot be refitted from scratch: no reset_parameters() "
            f"covers {left[:3]}{' ...' if len(left) > 3 else ''} (give their module one)."
        )
