"""What the fleet view draws, from one step's fleet keys: robot states, the queue, the markers.

Every robot has one state on a step: ``IDLE`` (waiting for its hard reset after a violation,
``("fleet", "idle")``), else who drove it (``("mix", "source")``: ``TEACHER``, ``LEARNER`` or
``EXPLORER``). The queue is the robots no teacher attends after the step's allocation that
want one (priority above ``-inf``), highest priority first.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> td = TensorDict({("mix", "source"): torch.tensor([[0], [1], [0]]),
    ...                  ("fleet", "idle"): torch.tensor([[False], [False], [True]]),
    ...                  ("fleet", "teacher"): torch.tensor([[0], [-1], [-1]]),
    ...                  ("fleet", "priority"): torch.tensor([[0.75], [0.25], [0.5]])}, [3])
    >>> robot_states(td).tolist() == [STATE_TEACHER, STATE_LEARNER, STATE_IDLE]
    True
    >>> queue_of(td, 5)
    [(2, 0.5), (1, 0.25)]
"""

from __future__ import annotations

import math
from typing import cast

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys

STATE_LEARNER, STATE_TEACHER, STATE_EXPLORER, STATE_IDLE = 0, 1, 2, 3
STATE_NAMES = {
    STATE_LEARNER: "learner",
    STATE_TEACHER: "teacher",
    STATE_EXPLORER: "explorer",
    STATE_IDLE: "idle: reset",
}
STATE_COLOURS = {  # the live view's colours of who drives, and red for a robot stopped
    STATE_LEARNER: (60, 160, 255),
    STATE_TEACHER: (255, 150, 20),
    STATE_EXPLORER: (210, 90, 210),
    STATE_IDLE: (230, 40, 40),
}
ATTENDED, PERSON = (245, 245, 245), (255, 230, 0)  # rings: any teacher there, the person's
ROBOT_RADIUS = 7  # pixels


def column(tensordict: TensorDictBase, key, default=None) -> torch.Tensor | None:
    """``tensordict[key]`` as one value per robot ``[N]`` (None where missing)."""
    value = tensordict.get(key, None)
    return default if value is None else value.reshape(tensordict.batch_size.numel())


def robot_states(tensordict: TensorDictBase) -> torch.Tensor:
    """int64 ``[N]``: each robot's state on the step (module docstring)."""
    n = tensordict.batch_size.numel()
    learner = torch.full((n,), keys.SOURCE_LEARNER)
    source = cast(torch.Tensor, column(tensordict, keys.MIX_SOURCE, learner)).long()
    state = torch.full_like(source, STATE_LEARNER)
    state = torch.where(source == keys.SOURCE_TEACHER, STATE_TEACHER, state)
    state = torch.where(source == keys.SOURCE_EXPLORER, STATE_EXPLORER, state)
    never_idle = torch.zeros(n, dtype=torch.bool)
    idle = cast(torch.Tensor, column(tensordict, keys.FLEET_IDLE, never_idle)).bool()
    return torch.where(idle.to(state.device), STATE_IDLE, state)


def queue_of(tensordict: TensorDictBase, length: int) -> list[tuple[int, float]]:
    """The top ``length`` robots of the queue, ``(robot, priority)``, highest first."""
    priority = column(tensordict, keys.FLEET_PRIORITY)
    teacher = column(tensordict, keys.FLEET_TEACHER)
    if priority is None or teacher is None:
        return []
    priority = priority.float().cpu()
    waiting = (teacher.cpu() < 0) & (priority > float("-inf"))
    score = torch.where(waiting, priority, float("-inf"))
    k = min(length, int(waiting.sum()))
    top = torch.topk(score, k).indices.tolist() if k else []
    return [(r, float(priority[r])) for r in top]


def priority_ranks(priority: torch.Tensor) -> torch.Tensor:
    """Float ``[N]`` in ``[0, 1]``: each robot's priority rank (1 the highest; 0 for ``-inf``)."""
    n = len(priority)
    order = torch.argsort(priority.float().cpu(), stable=True)
    rank = torch.empty(n)
    rank[order] = torch.arange(n, dtype=torch.float32) / max(n - 1, 1)
    return torch.where(priority.cpu() == float("-inf"), 0.0, rank)


def format_priority(value: float) -> str:
    """A priority as the queue shows it (``-inf``: wants no teacher)."""
    return "-inf" if value == float("-inf") else f"{value:.3g}" if math.isfinite(value) else "inf"


def draw_robot(
    pygame,
    screen,
    centre,
    state: int,
    rank: float,
    *,
    attended: bool,
    person: bool,
    label: str,
    font,
) -> None:
    """One robot: a disc in its state's colour, a priority bar above it (as long as its rank),
    a white ring where a teacher attends it, a yellow one where the person does, its number."""
    x, y = int(round(centre[0])), int(round(centre[1]))
    r = ROBOT_RADIUS
    if person:
        pygame.draw.circle(screen, PERSON, (x, y), r + 6, 3)
    if attended:
        pygame.draw.circle(screen, ATTENDED, (x, y), r + 2, 2)
    pygame.draw.circle(screen, STATE_COLOURS[state], (x, y), r)
    width = int(round(2 + 14 * rank))
    pygame.draw.rect(screen, (250, 250, 120), (x - 8, y - r - 9, width, 3))
    screen.blit(font.render(label, True, (250, 250, 250)), (x + r + 3, y - r))
