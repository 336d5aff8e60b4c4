"""pygame, started once: the import with a clear error, audio silenced, one window.

The keyboard reads its key events from the window that has the focus, so every pygame part
of the library (:class:`~torchrl_upms.human.keyboard.KeyboardInput`,
:class:`~torchrl_upms.human.gamepad.GamepadInput`, :class:`~torchrl_upms.human.view.LiveView`)
shares the one window this module opens. Headless runs set ``SDL_VIDEODRIVER=dummy``.
"""

from __future__ import annotations

import os

WINDOW_TITLE = "torchrl_upms: teach"


def import_pygame():
    """``pygame``, or an ImportError naming the extra to install."""
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")  # no sound is used; silences ALSA
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    # A plain software framebuffer: SDL's GL-accelerated one takes a GLX context, which breaks
    # an EGL renderer in the same process (the Duckietown simulator: X_GLXMakeCurrent BadAccess).
    os.environ.setdefault("SDL_FRAMEBUFFER_ACCELERATION", "0")
    try:
        import pygame
    except ImportError as err:
        raise ImportError(
            "A human teacher needs pygame: pip install 'torchrl-upms[human]' "
            "(or pip install 'pygame>=2.5')."
        ) from err
    return pygame


def window(size: tuple[int, int] | None = None, title: str = WINDOW_TITLE):
    """The display surface: the open window (resized to ``size`` if given), else a new one
    (``size`` or 320 x 120)."""
    pygame = import_pygame()
    if not pygame.display.get_init():
        pygame.display.init()
    surface = pygame.display.get_surface()
    if surface is None or (size is not None and surface.get_size() != tuple(size)):
        size = size or (320, 120)
        surface = pygame.display.set_mode(size)
        pygame.display.set_caption(title)
    return surface
