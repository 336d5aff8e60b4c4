"""TeachingSession: a person wired into one training run.

It records the input device to a file (:class:`~torchrl_upms.human.input.InputRecorder`),
makes the :class:`~torchrl_upms.human.teacher.HumanTeacher`, appends the
:class:`~torchrl_upms.human.view.LiveView` and :class:`~torchrl_upms.human.pacing.RealTimePacing`
to the env, and connects the trainer: the quit key calls
:meth:`~torchrl_upms.trainers.trainer.InteractiveTrainer.request_stop`, the training phase shows its
progress, and the view follows the policy's episode.

    session = TeachingSession(make_input("keyboard"), CommandMapping.lane(), record_to=path)
    env = session.attach_env(make_env("lane", num_envs=1))
    trainer = InteractiveTrainer(env, session.teacher, learner, "hg-dagger", ...)
    session.attach_trainer(trainer)
    trainer.train(resume=True)
"""

from __future__ import annotations

import os
from pathlib import Path

from torchrl.envs import EnvBase, TransformedEnv

from torchrl_upms.human.input import InputDevice, InputRecorder, ScriptedInput
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.human.pacing import RealTimePacing, env_frame_rate
from torchrl_upms.human.teacher import HumanTeacher
from torchrl_upms.human.view import LiveView

INPUTS = ("keyboard", "gamepad", "replay")


def make_input(kind: str, replay: str | os.PathLike | None = None) -> InputDevice:
    """The device ``kind``: ``"keyboard"``, ``"gamepad"`` or ``"replay"`` (of the recording
    ``replay``)."""
    if kind not in INPUTS:
        raise ValueError(f"Unknown input {kind!r}; choose one of {INPUTS}.")
    if kind == "replay":
        if replay is None:
            raise ValueError("input='replay' needs the recording to replay (replay=PATH).")
        return ScriptedInput.from_file(replay)
    if kind == "gamepad":
        from torchrl_upms.human.gamepad import GamepadInput

        return GamepadInput()
    from torchrl_upms.human.keyboard import KeyboardInput

    return KeyboardInput()


class TeachingSession:
    """One run taught by a person.

    Args:
        device: the input device (shared by several sessions if needed; never closed here).
        mapping: command to action.
        record_to: the JSONL file every poll is appended to (None: not recorded).
        takeover: ``"hold"`` or ``"toggle"``.
        view: show the :class:`~torchrl_upms.human.view.LiveView`.
        pace: hold the env to its frame rate (a ``RealTimePacing`` transform).
        frame_rate: the pace (default: the env's own, ``env_frame_rate(env)``).
        horizon: steps per episode, for the view.
        screenshot, frame_fn: the view's (see :class:`~torchrl_upms.human.view.LiveView`).
    """

    def __init__(
        self,
        device: InputDevice,
        mapping: CommandMapping,
        *,
        record_to: str | os.PathLike | None = None,
        takeover: str = "hold",
        view: bool = True,
        pace: bool = True,
        frame_rate: float | None = None,
        horizon: int | None = None,
        screenshot: str | os.PathLike | None = None,
        frame_fn=None,
    ) -> None:
        self.recorder = None if record_to is None else InputRecorder(device, Path(record_to))
        self.view = None
        if view:
            self.view = self.make_view(horizon=horizon, screenshot=screenshot, frame_fn=frame_fn)
        on_pause = self.view.show_paused if self.view is not None else None
        self.teacher = self.make_teacher(
            self.recorder or device, mapping, takeover=takeover, on_pause=on_pause
        )
        if self.view is not None:
            self.view.teacher = self.teacher
        self.pace, self.frame_rate = pace, frame_rate
        self.pacing: RealTimePacing | None = None

    def make_view(self, **options) -> LiveView:
        """The window (``options``: the view's)."""
        return LiveView(**options)

    def make_teacher(self, device: InputDevice, mapping: CommandMapping, **options):
        """The person's teacher (``options``: the teacher's)."""
        return HumanTeacher(device, mapping, **options)

    def check_env(self, env: EnvBase) -> None:
        """A person drives one robot: the env's batch must be 1."""
        if env.batch_size.numel() > 1:
            raise ValueError(
                f"A teaching session drives one robot; the env has batch {list(env.batch_size)}."
            )

    def attach_env(self, env: EnvBase) -> TransformedEnv:
        """``env`` with the view and the pacing appended (returned; transformed in place when
        it already is a ``TransformedEnv``)."""
        self.check_env(env)
        if not isinstance(env, TransformedEnv):
            env = TransformedEnv(env)
        if self.view is not None:
            env.append_transform(self.view)
        if self.pace:
            rate = self.frame_rate or env_frame_rate(env)
            if rate is None:
                raise ValueError(
                    f"{type(env.base_env).__name__} tells no frame rate: pass frame_rate= to "
                    "pace it in real time."
                )
            self.pacing = RealTimePacing(rate)
            env.append_transform(self.pacing)
        return env

    def attach_trainer(self, trainer) -> None:
        """The quit key stops ``trainer``; its training phase and episodes show in the view."""
        self.teacher.on_quit(trainer.request_stop)
        if self.view is not None:
            view = self.view
            view.policy = trainer.policy
            trainer.register_training_hook(view.show_training)

    def close(self) -> None:
        """Closes the recording (the device and the window stay open for the next run)."""
        if self.recorder is not None:
            self.recorder.close()
