"""pygame, started once: the import with a clear error, audio silenced, one window.

The keyboard reads its key events from the window that has the focus, so every pygame part
of the library (:class:`~torchrl_upms.human.keyboard.KeyboardInput`,
:class:`~torchrl_upms.human.gamepad.GamepadInput`, :class:`~torchrl_upms.human.view.LiveView`)
shares the one window this module opens. Headless runs set ``SDL_VIDEODRIVER=dummy``.

A window nobody can see is an error: when SDL finds no display and falls back on its own to a
headless driver (``offscreen``, ``dummy``), :func:`window` raises, naming the fix; a program
that asks for one (``SDL_VIDEODRIVER=dummy``: tests, scripted input) gets it.
:func:`require_display` is the stricter check of a run a person is to see (the examples'
``--teacher human``): any headless driver is an error there.
"""

from __future__ import annotations

import os

WINDOW_TITLE = "torchrl_upms: teach"
HEADLESS_DRIVERS = ("dummy", "offscreen")
DISPLAY_FIX = (
    "Run it in a desktop session, or point DISPLAY at an X server (e.g. `Xvfb :1 & export "
    "DISPLAY=:1`) and leave SDL_VIDEODRIVER unset"
)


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


def video_driver() -> str | None:
    """The video driver SDL picked (pygame's display started if it was not), or None when
    it found none (the display left stopped)."""
    pygame = import_pygame()
    try:
        if not pygame.display.get_init():
            pygame.display.init()
        return pygame.display.get_driver()
    except pygame.error:  # e.g. SDL_VIDEODRIVER=x11 with no X server
        return None


def no_display(needed_by: str, fix: str = DISPLAY_FIX) -> RuntimeError:
    """The error of ``needed_by`` finding no display, naming the driver and ``fix``."""
    driver = video_driver()
    asked = os.environ.get("SDL_VIDEODRIVER")
    found = "no video driver" if driver is None else f"only its {driver!r} video driver"
    why = f"SDL_VIDEODRIVER={asked}" if asked else "DISPLAY and WAYLAND_DISPLAY are unset"
    if not asked and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        why = f"DISPLAY={os.environ.get('DISPLAY')!r} could not be opened"
    return RuntimeError(
        f"{needed_by} needs a window a person can see, but SDL found {found} ({why}): "
        f"nothing would be shown and no key would arrive. {fix}."
    )


def require_display(needed_by: str, fix: str = DISPLAY_FIX) -> None:
    """Raises :func:`no_display`'s RuntimeError unless SDL has a real display (any headless
    driver, asked for or not, is an error)."""
    driver = video_driver()
    if driver is None or driver in HEADLESS_DRIVERS:
        raise no_display(needed_by, fix)


def window(
    size: tuple[int, int] | None = None, title: str = WINDOW_TITLE, *, headless: bool = False
):
    """The display surface: the open window (resized to ``size`` if given), else a new one
    (``size`` or 320 x 120).

    Args:
        size: the window's size in pixels.
        title: its title.
        headless: accept SDL's headless fallback (a gamepad reads the event queue, not a
            visible window).

    Raises:
        RuntimeError: SDL found no display and fell back on its own to a headless driver
            (``SDL_VIDEODRIVER`` unset), and ``headless`` is False; the message names the fix.
    """
    pygame = import_pygame()
    driver = video_driver()
    fell_back = driver in HEADLESS_DRIVERS and not os.environ.get("SDL_VIDEODRIVER")
    if driver is None or (fell_back and not headless):
        raise no_display("A pygame window")
    surface = pygame.display.get_surface()
    if surface is None or (size is not None and surface.get_size() != tuple(size)):
        size = size or (320, 120)
        surface = pygame.display.set_mode(size)
        pygame.display.set_caption(title)
    return surface
