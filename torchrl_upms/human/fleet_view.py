"""FleetView: what a person teaching one slot of a fleet sees, drawn after every step.

A :class:`~torchrl_upms.human.view.LiveView` (a TorchRL transform appended to the env, in the
one pygame window; the training and pause screens are its) that draws, on every step:

* the env's top-down map with every robot where it is, coloured by its state (learner,
  teacher, explorer, idle waiting for its reset: :mod:`~torchrl_upms.human.fleet_draw`), a bar
  as long as its priority's rank (``("fleet", "priority")``), a white ring where a teacher
  attends it, a yellow one on the robot the person attends, and its number;
* the queue: the robots of highest priority that no teacher attends, with their priority;
* the camera (``"pixels"``) of the robot the person attends, when the env has one;
* the person's status: their robot, takeover, command, the reset it waits for, the keys.

It never reads the event queue (the input device does), so it cannot swallow a key press.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
from tensordict import NestedKey, TensorDictBase

from torchrl_upms import keys
from torchrl_upms.checks import check_int, check_positive
from torchrl_upms.human.fleet_draw import (
    STATE_COLOURS,
    STATE_NAMES,
    column,
    draw_robot,
    format_priority,
    priority_ranks,
    queue_of,
    robot_states,
)
from torchrl_upms.human.view import DIM, TEXT, TOPDOWN_PIXELS_PER_METRE, LiveView, as_frame

MAP = (400, 400)  # the map panel; the camera and the queue are right of it
SIDE = (320, 240)
STATUS = 80
HELP = (
    "TAB: top of queue   hold SPACE: take over   arrows/WASD: steer   BACKSPACE: release   "
    "R: reset   P: pause   ESC: stop"
)


def fit(size: tuple[int, int], panel: tuple[int, int]) -> tuple[float, int, int]:
    """The scale and the offset that fit a ``size`` (w, h) frame in ``panel``, centred.

    Examples:
        >>> fit((200, 100), (400, 400))
        (2.0, 0, 100)
    """
    scale = min(panel[0] / size[0], panel[1] / size[1])
    return scale, (panel[0] - int(size[0] * scale)) // 2, (panel[1] - int(size[1] * scale)) // 2


class FleetView(LiveView):
    """The fleet's teaching window (module docstring).

    Args:
        teacher: the person's teacher (a :class:`~torchrl_upms.human.fleet_person.FleetPerson`:
            its takeover and command are shown), or None.
        live_slot: the teacher id the person holds.
        pose_key: the env's key of every robot's pose ``[*B, >= 2]`` (``x``, ``z`` in metres
            first: the lane envs' ``("robot", "pose")``); None: no robot is drawn.
        frame_fn: the map's frame (default: the env's ``render()``, at
            ``TOPDOWN_PIXELS_PER_METRE`` where it takes ``pixels_per_metre``).
        pixels_per_metre: the frame's scale (where a pose is drawn).
        queue_length: the robots of the queue shown.
        horizon, screenshot, title: the :class:`~torchrl_upms.human.view.LiveView`'s.

    Examples:
        >>> import os; os.environ["SDL_VIDEODRIVER"] = "dummy"  # headless
        >>> import torch
        >>> from tensordict import TensorDict
        >>> view = FleetView(pose_key="pose", frame_fn=lambda: np.zeros((100, 100, 3), np.uint8),
        ...                  pixels_per_metre=100.0)
        >>> td = TensorDict({"pose": torch.tensor([[0.5, 0.5]]), ("mix", "source"):
        ...                  torch.tensor([[0]]), ("fleet", "teacher"): torch.tensor([[-1]])}, [1])
        >>> view.draw(td)
        >>> x, y = view.map_position(0.5, 0.5)
        >>> tuple(view.screen.get_at((x, y)))[:3] == STATE_COLOURS[1]  # the teacher drives
        True
    """

    window_size = (MAP[0] + SIDE[0], MAP[1] + STATUS)

    def __init__(
        self,
        teacher=None,
        *,
        live_slot: int = 0,
        pose_key: NestedKey | None = None,
        frame_fn: Callable[[], object] | bool | None = None,
        pixels_per_metre: float = TOPDOWN_PIXELS_PER_METRE,
        queue_length: int = 6,
        horizon: int | None = None,
        screenshot: str | os.PathLike | None = None,
        title: str = "torchrl_upms: teach a fleet",
    ) -> None:
        check_int("live_slot", live_slot, low=0)
        check_positive("pixels_per_metre", pixels_per_metre)
        check_int("queue_length", queue_length, low=1)
        super().__init__(
            teacher, frame_fn=frame_fn, horizon=horizon, screenshot=screenshot, title=title
        )
        self.live_slot, self.pose_key = live_slot, pose_key
        self.pixels_per_metre, self.queue_length = float(pixels_per_metre), queue_length
        self.small = self.pygame.font.Font(None, 18)
        self._map = (1.0, 0, 0)  # the last frame's scale and offset on the screen

    # ------------------------------------------------------------- transform
    def _person_robot(self, tensordict: TensorDictBase) -> int | None:
        teacher = column(tensordict, keys.FLEET_TEACHER)
        if teacher is None:
            return None
        mine = (teacher == self.live_slot).nonzero()
        return int(mine[0, 0]) if len(mine) else None

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        self.step += 1
        if self.policy is not None:
            self.episode = int(getattr(self.policy, "episode", self.episode))
        robot = self._person_robot(tensordict)
        queried = column(tensordict, keys.TEACHER_QUERIED)
        if robot is not None and queried is not None:  # the person drove (gave a label)
            asked = int(queried[robot]) * (self.teacher is None or bool(self.teacher.active))
            self.episode_interventions += asked
            self.interventions += asked
        self.draw(tensordict, next_tensordict)
        return next_tensordict

    # ---------------------------------------------------------------- drawing
    def map_position(self, x: float, z: float) -> tuple[int, int]:
        """The window pixel of the map point ``(x, z)`` (metres) on the last frame drawn."""
        scale, left, top = self._map
        ppm = self.pixels_per_metre * scale
        return int(round(left + x * ppm)), int(round(top + z * ppm))

    def _draw_map(self, tensordict: TensorDictBase, poses, person: int | None) -> None:
        frame = self._second_frame()
        if frame is not None:
            h, w = frame.shape[:2]
            scale, left, top = self._map = fit((w, h), MAP)
            surface = self.pygame.image.frombuffer(
                np.ascontiguousarray(frame).tobytes(), (w, h), "RGB"
            )
            size = (max(1, int(w * scale)), max(1, int(h * scale)))
            self.screen.blit(self.pygame.transform.scale(surface, size), (left, top))
        if poses is None:
            return
        states = robot_states(tensordict)
        priority = column(tensordict, keys.FLEET_PRIORITY)
        ranks = priority_ranks(priority) if priority is not None else states.float() * 0
        teacher = column(tensordict, keys.FLEET_TEACHER)
        for robot in range(len(poses)):
            draw_robot(
                self.pygame,
                self.screen,
                self.map_position(*poses[robot, :2].tolist()),
                int(states[robot]),
                float(ranks[robot]),
                attended=teacher is not None and int(teacher[robot]) >= 0,
                person=robot == person,
                label=str(robot),
                font=self.small,
            )

    def _draw_side(self, tensordict: TensorDictBase, person: int | None) -> None:
        x0 = MAP[0]
        camera = as_frame(self._row_of(tensordict, keys.PIXELS, person))
        if camera is not None:
            h, w = camera.shape[:2]
            scale, left, top = fit((w, h), SIDE)
            surface = self.pygame.image.frombuffer(camera.tobytes(), (w, h), "RGB")
            size = (max(1, int(w * scale)), max(1, int(h * scale)))
            self.screen.blit(self.pygame.transform.scale(surface, size), (x0 + left, top))
        elif person is None:
            self._text("no robot attended:", (x0 + 8, 100), DIM)
            self._text("TAB attends the top of the queue", (x0 + 8, 122), DIM)
        y = SIDE[1] + 6
        self._text("queue (robot, priority):", (x0 + 8, y))
        for i, (robot, value) in enumerate(queue_of(tensordict, self.queue_length)):
            self._text(
                f"{i + 1}. robot {robot}   {format_priority(value)}",
                (x0 + 16, y + 20 + 18 * i),
                TEXT,
                self.small,
            )
        for i, state in enumerate(STATE_NAMES):  # the legend
            pos = (x0 + 8 + 78 * i, MAP[1] - 16)
            self.pygame.draw.circle(self.screen, STATE_COLOURS[state], (pos[0] + 5, pos[1] + 6), 5)
            self._text(STATE_NAMES[state], (pos[0] + 13, pos[1]), DIM, self.small)

    def _row_of(self, tensordict: TensorDictBase, key, robot: int | None):
        value = tensordict.get(key, None)
        if value is None or robot is None:
            return None
        return value.reshape(-1, *value.shape[len(tensordict.batch_size) :])[robot]

    def _draw_status(self, tensordict: TensorDictBase, person: int | None) -> None:
        y0 = MAP[1] + 4
        horizon = f"/{self.horizon}" if self.horizon else ""
        line = f"you are teacher {self.live_slot}: "
        line += "no robot" if person is None else f"robot {person}"
        if self.teacher is not None:
            state = self.teacher.state
            held = "TAKEOVER" if self.teacher.active else "released"
            line += f"   {held}   command ({state.command[0]:+.2f}, {state.command[1]:+.2f})"
        left = self._row_of(tensordict, keys.FLEET_RESET_LEFT, person)
        idle = self._row_of(tensordict, keys.FLEET_IDLE, person)
        if idle is not None and bool(idle.reshape(-1)[0]):
            line += f"   WAITS FOR ITS RESET (R): {int(left.reshape(-1)[0])} steps owed"
        self._text(line, (8, y0))
        self._text(
            f"episode {self.episode}   step {self.step}{horizon}   your interventions "
            f"{self.episode_interventions} (run {self.interventions})",
            (8, y0 + 22),
        )
        self._text(HELP, (8, y0 + 46), DIM, self.small)

    def draw(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase | None = None):
        """Draws one step: the map (robots where ``next_tensordict`` has them, else where
        ``tensordict`` does), the camera, the queue and the status."""
        self.screen.fill((24, 24, 28))
        person = self._person_robot(tensordict)
        poses = None
        for source in (next_tensordict, tensordict):
            if self.pose_key is not None and source is not None and poses is None:
                pose = source.get(self.pose_key, None)
                poses = None if pose is None else pose.reshape(source.batch_size.numel(), -1)
        self._draw_map(tensordict, None if poses is None else poses.cpu(), person)
        self._draw_side(tensordict, person)
        self._draw_status(tensordict, person)
        self.pygame.display.flip()
        self.pygame.event.pump()
        source = self._row_of(tensordict, keys.MIX_SOURCE, person)
        self._maybe_save(source if self.teacher is None or self.teacher.active else None)
