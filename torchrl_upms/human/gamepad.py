"""GamepadInput: a game controller through pygame's joystick API.

The left stick steers (``x`` right, ``y`` forward: SDL reports a stick pushed forward as a
negative axis value, so ``y`` is inverted), the right trigger or the right shoulder button
takes over, Start pauses and Back stops. :class:`GamepadLayout` holds the indices (SDL's
numbering of an Xbox-style pad by default) and turns raw axis and button values into an
:class:`~torchrl_upms.human.input.InputState`, so the mapping is testable on recorded values
without a device. The keyboard's P and ESC work too (the window has the focus).

Examples:
    >>> layout = GamepadLayout()
    >>> axes = [0.5, -1.0, 0.0, 0.0, -1.0, 0.9]  # stick half right, full forward, RT pulled
    >>> command, takeover = layout.read(axes, [0] * 11)
    >>> command, takeover
    ((0.5, 1.0), True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from torchrl_upms.human.input import InputState
from torchrl_upms.human.pygame_window import import_pygame, window

NO_GAMEPAD = (
    "No gamepad found (pygame.joystick.get_count() == 0). Connect one (USB or Bluetooth) and "
    "check that the system sees it (Linux: ls /dev/input/js*; it needs read access to "
    "/dev/input/event*), or teach with --input keyboard."
)


@dataclass(frozen=True)
class GamepadLayout:
    """Which axes and buttons do what (indices as pygame's joystick reports them).

    Attributes:
        steer_axis, forward_axis: the command's ``x`` and ``y`` axes.
        invert_forward: flip ``y`` (SDL: stick forward is negative).
        takeover_axis: an analog trigger (resting at -1, pulled at +1), or None.
        takeover_threshold: the trigger value from which it counts as held.
        takeover_button: a button that takes over too, or None.
        pause_button, quit_button: Start and Back.
    """

    steer_axis: int = 0
    forward_axis: int = 1
    invert_forward: bool = True
    takeover_axis: int | None = 5
    takeover_threshold: float = 0.0
    takeover_button: int | None = 5
    pause_button: int = 7
    quit_button: int = 6

    def read(self, axes: Sequence[float], buttons: Sequence[int]) -> tuple[tuple, bool]:
        """The command and takeover held from raw axis values and button states.

        Raises:
            ValueError: the pad has fewer axes or buttons than the layout reads (both named).
        """
        need_axes = max(self.steer_axis, self.forward_axis, self.takeover_axis or 0) + 1
        need_buttons = max(self.takeover_button or 0, self.pause_button, self.quit_button) + 1
        if len(axes) < need_axes or len(buttons) < need_buttons:
            raise ValueError(
                f"This gamepad reports {len(axes)} axes and {len(buttons)} buttons; the layout "
                f"reads axis {need_axes - 1} and button {need_buttons - 1}: pass a "
                "GamepadLayout with indices it has."
            )

        def clip(value: float) -> float:
            return max(-1.0, min(1.0, float(value)))

        y = clip(axes[self.forward_axis])
        command = (clip(axes[self.steer_axis]), -y if self.invert_forward else y)
        held = self.takeover_button is not None and bool(buttons[self.takeover_button])
        if self.takeover_axis is not None:
            held = held or axes[self.takeover_axis] > self.takeover_threshold
        return command, held


class GamepadInput:
    """The first (or ``index``-th) gamepad as an :class:`~torchrl_upms.human.input.InputDevice`.

    Raises:
        RuntimeError: no gamepad is connected (the message says how to fix it).
    """

    def __init__(self, index: int = 0, layout: GamepadLayout | None = None) -> None:
        pygame = self.pygame = import_pygame()
        window(headless=True)  # the event queue (Start, Back, the keyboard's P and ESC)
        pygame.joystick.init()
        count = pygame.joystick.get_count()
        if count == 0:
            raise RuntimeError(NO_GAMEPAD)
        if not 0 <= index < count:
            raise RuntimeError(f"Gamepad index {index} out of range: {count} connected.")
        self.joystick = pygame.joystick.Joystick(index)
        self.joystick.init()
        self.layout = layout or GamepadLayout()
        self.was_held = False
        self.paused = self.quit = False

    def poll(self) -> InputState:
        pygame, layout = self.pygame, self.layout
        for event in pygame.event.get():  # unfiltered: a filtered get groups events by type
            if event.type == pygame.QUIT:
                self.quit = True
            elif event.type == pygame.KEYDOWN:
                self.paused ^= event.key == pygame.K_p
                self.quit |= event.key == pygame.K_ESCAPE
            elif event.type == pygame.JOYBUTTONDOWN and event.button == layout.pause_button:
                self.paused = not self.paused
            elif event.type == pygame.JOYBUTTONDOWN and event.button == layout.quit_button:
                self.quit = True
        js = self.joystick
        axes = [js.get_axis(i) for i in range(js.get_numaxes())]
        buttons = [js.get_button(i) for i in range(js.get_numbuttons())]
        command, held = layout.read(axes, buttons)
        presses = int(held and not self.was_held)
        self.was_held = held
        return InputState(command, held, presses, self.paused, self.quit)

    def close(self) -> None:
        self.joystick.quit()
