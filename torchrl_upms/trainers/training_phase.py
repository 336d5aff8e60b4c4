"""train_epochs: the training phase of an episode (epochs of minibatches over every row).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms.trainers.aggregation import AggregatedDataset
    >>> from torchrl_upms.trainers.losses import ImitationLoss
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> learner = make_state_learner(3)
    >>> data = AggregatedDataset(["observation"], max_size=8)
    >>> _ = data.buffer.extend(TensorDict(
    ...     {"observation": torch.randn(8, 3), "label": torch.zeros(8, 2)}, [8]))
    >>> loss = train_epochs(data, ImitationLoss(learner), torch.optim.Adagrad(
    ...     learner.parameters(), lr=1e-3), epochs=2, batch_size=4)
    >>> loss > 0
    True
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torchrl.objectives import LossModule


def train_epochs(
    dataset,
    loss: LossModule,
    optimizer: torch.optim.Optimizer,
    *,
    epochs: int,
    batch_size: int,
    hooks: Sequence[Callable[[int, int], None]] = (),
) -> float | None:
    """Minimises ``loss`` (its ``"loss_imitation"``) over every row of ``dataset`` for
    ``epochs`` shuffled epochs in minibatches of ``batch_size``; the mean loss per row (None
    when nothing was trained).

    Args:
        dataset: an :class:`~torchrl_upms.trainers.aggregation.AggregatedDataset` (its ``epochs``).
        loss: the loss module; its learner is put in training mode.
        optimizer: steps once per minibatch.
        epochs, batch_size: the phase's length and minibatch size.
        hooks: called ``hook(done, total)`` after every minibatch (``total`` in the phase).
    """
    loss.learner.train()
    total, count = 0.0, 0
    phase = epochs * -(-len(dataset) // batch_size)  # minibatches in this phase
    for done, batch in enumerate(dataset.epochs(epochs, batch_size), 1):
        value = loss(batch)["loss_imitation"]
        optimizer.zero_grad()
        value.backward()
        optimizer.step()
        total, count = total + float(value.detach()) * len(batch), count + len(batch)
        for hook in hooks:
            hook(done, phase)
    return total / count if count else None
