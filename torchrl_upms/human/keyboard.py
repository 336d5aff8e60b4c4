"""KeyboardInput: take over with SPACE, steer with the arrows or WASD, in a pygame window.

Key state is tracked from the window's KEYDOWN / KEYUP events (not ``pygame.key.get_pressed``,
which misses events posted by a program, as tests do), so a real key and a posted event are
read the same way.

========================  ===============================================
key                       effect
========================  ===============================================
SPACE (held)              take over (toggle mode: each press flips it)
arrows / WASD             steer: left / right is ``x``, up / down is ``y``
TAB                       a fleet: attend the top of the queue
BACKSPACE                 a fleet: release the robot attended
R                         a fleet: reset the robot attended (after a
                          violation)
P                         pause / resume
ESC, or closing the       stop: the episode ends, the checkpoint is
window                    written, the program exits
========================  ===============================================

Examples:
    >>> import os; os.environ["SDL_VIDEODRIVER"] = "dummy"  # headless
    >>> from torchrl_upms.human.pygame_window import import_pygame
    >>> pygame = import_pygame()
    >>> keyboard = KeyboardInput()
    >>> for key in (pygame.K_SPACE, pygame.K_LEFT):
    ...     _ = pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=key))
    >>> state = keyboard.poll()
    >>> state.takeover, state.command, state.presses
    (True, (-1.0, 0.0), 1)
    >>> _ = pygame.event.post(pygame.event.Event(pygame.KEYUP, key=pygame.K_SPACE))
    >>> keyboard.poll().takeover
    False
"""

from __future__ import annotations

from torchrl_upms.human.input import REQUESTS, InputState
from torchrl_upms.human.pygame_window import import_pygame, window


class KeyboardInput:
    """The keyboard of the teaching window as an :class:`~torchrl_upms.human.input.InputDevice`.

    Args:
        takeover_key, pause_key, quit_key: pygame key names (``pygame.key.key_code`` names).
        request_keys: the key name of each fleet request (``input.REQUESTS``).
    """

    def __init__(
        self,
        *,
        takeover_key: str = "space",
        pause_key: str = "p",
        quit_key: str = "escape",
        request_keys: dict[str, str] | None = None,
    ):
        pygame = self.pygame = import_pygame()
        window()  # key events go to a window: open one unless the live view already has
        code = pygame.key.key_code
        self.takeover_key, self.pause_key, self.quit_key = (
            code(takeover_key),
            code(pause_key),
            code(quit_key),
        )
        k = pygame
        self.axes = {  # key -> (axis, sign)
            k.K_LEFT: (0, -1.0),
            k.K_a: (0, -1.0),
            k.K_RIGHT: (0, 1.0),
            k.K_d: (0, 1.0),
            k.K_UP: (1, 1.0),
            k.K_w: (1, 1.0),
            k.K_DOWN: (1, -1.0),
            k.K_s: (1, -1.0),
        }
        names = request_keys or {"next": "tab", "release": "backspace", "reset": "r"}
        unknown = sorted(set(names) - set(REQUESTS))
        if unknown:
            raise ValueError(f"request_keys names {unknown}; the requests are {REQUESTS}.")
        self.requests = {code(key): name for name, key in names.items()}
        self.held: set[int] = set()
        self.paused = self.quit = False

    def poll(self) -> InputState:
        pygame, presses, requests = self.pygame, 0, []
        for event in pygame.event.get():  # unfiltered: a filtered get groups events by type
            if event.type == pygame.QUIT:
                self.quit = True
            elif event.type == pygame.KEYDOWN:
                if event.key not in self.held and event.key == self.takeover_key:
                    presses += 1
                if event.key not in self.held and event.key in self.requests:
                    requests.append(self.requests[event.key])
                self.held.add(event.key)
                if event.key == self.pause_key:
                    self.paused = not self.paused
                elif event.key == self.quit_key:
                    self.quit = True
            elif event.type == pygame.KEYUP:
                self.held.discard(event.key)
        command = [0.0, 0.0]
        for key in self.held:
            if key in self.axes:
                axis, sign = self.axes[key]
                command[axis] += sign
        command = tuple(max(-1.0, min(1.0, c)) for c in command)
        return InputState(
            command=command,
            takeover=self.takeover_key in self.held,
            presses=presses,
            pause=self.paused,
            quit=self.quit,
            requests=tuple(requests),
        )

    def close(self) -> None:
        """Leaves the window to the view (which closes pygame)."""
