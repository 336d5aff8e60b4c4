"""Who teaches each run: the script, a person or a simulated person in its place, as the run
spec's teacher says (:class:`~torchrl_upms.run_spec.TeacherSpec`).

:class:`Teaching` keeps what every run of a command shares (one input device and its window)
and, per run, puts a person (a :class:`~torchrl_upms.human.session.TeachingSession`: the device,
the recording of its polls to ``OUT/inputs/RUN.jsonl``, the live view and the pace) or a
:class:`~torchrl_upms.human.simulated.SimulatedHuman` in the scripted teacher's place; the
person steers through the command mapping the spec names (:func:`person_mapping`). The run
builder (:func:`~torchrl_upms.data.run_builder.build_trainer`) calls :meth:`Teaching.setup`.

Examples:
    >>> import tempfile
    >>> from torchrl_upms.envs import make_env, make_teacher
    >>> from torchrl_upms.run_spec import AlgorithmSpec, Recipe, RunSpec, TeacherSpec
    >>> script = Recipe("torchrl_upms.envs.make.make_teacher", {})
    >>> spec = RunSpec(AlgorithmSpec("upms"), teacher=TeacherSpec(script, kind="simulated-human"))
    >>> env, teacher = Teaching(tempfile.mkdtemp()).setup(
    ...     spec, make_env("lane", num_envs=1, obs="state", seed=0), make_teacher())
    >>> type(teacher).__name__
    'SimulatedHuman'
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torchrl.envs import EnvBase

from torchrl_upms.human.flaws import HumanFlaws
from torchrl_upms.human.input import InputDevice, ScriptedInput
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.human.pacing import env_frame_rate
from torchrl_upms.human.session import TeachingSession, make_input
from torchrl_upms.human.simulated import SimulatedHuman
from torchrl_upms.run_spec import RunSpec, TeacherSpec


def person_mapping(name: str | None, env: EnvBase, script: Any) -> CommandMapping:
    """A person's command mapping: the lane's (no key: the script's cruise speed), a box
    action's, CarRacing's or MetaDrive's."""
    if name == "lane":
        return CommandMapping.lane(cruise=script.speed)
    if name == "car-racing":
        return CommandMapping.car_racing()  # steer: left / right; up: gas; down: brake
    if name == "metadrive":
        return CommandMapping.metadrive()  # left / right: steer; up: throttle; down: brake
    return CommandMapping.for_box(env.action_spec)  # right: a positive action


def simulated_person(spec: RunSpec, env: EnvBase, script: Any, action_spec) -> SimulatedHuman:
    """The script with the flaws of the spec's teacher, its delays in the env's steps (an env
    that tells no frame rate is a ``ValueError``), seeded with the run's seed."""
    assert spec.teacher is not None
    rate = env_frame_rate(env)
    if rate is None:
        raise ValueError(
            f"{type(env).__name__} tells no frame rate for the simulated human's delays."
        )
    return SimulatedHuman.from_flaws(
        script,
        HumanFlaws(**spec.teacher.flaws),
        frame_rate=rate,
        action_spec=action_spec,
        seed=spec.trainer.seed,
    )


class Teaching:
    """Who teaches each run of a recipe, as its spec's teacher says
    (:class:`~torchrl_upms.run_spec.TeacherSpec`): one input device (and one window)
    for every run, a recording of each run's inputs in ``out / "inputs"``.

    Args:
        out: the recipe's output folder.
    """

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.device: InputDevice | None = None
        self.session: TeachingSession | None = None
        self.stopped = False

    def recording(self, run: str) -> Path:
        """Where the run's input stream is recorded."""
        return self.out / "inputs" / f"{run}.jsonl"

    def _device(self, teacher: TeacherSpec, run: str) -> InputDevice:
        if teacher.input == "replay":
            source = Path(str(teacher.replay))
            return ScriptedInput.from_file(source / f"{run}.jsonl" if source.is_dir() else source)
        if self.device is None:  # one keyboard or gamepad (and one window) for every run
            self.device = make_input(teacher.input)
        return self.device

    def open_session(self, session_cls: type, spec: RunSpec, env: EnvBase, script, **extra):
        """The person's session of the run ``spec`` (``session_cls``: a
        :class:`~torchrl_upms.human.session.TeachingSession` or a fleet's): its device, the
        recording of its polls (not of a replay), the live view and the pace of a live person,
        the mapping the spec's teacher names (``extra``: the session class's own options)."""
        teacher = spec.teacher
        assert teacher is not None
        live = teacher.input != "replay"
        return session_cls(
            self._device(teacher, spec.name),
            person_mapping(teacher.mapping, env, script),
            record_to=None if not live else self.recording(spec.name),
            takeover=teacher.takeover,
            view=live and teacher.view,
            pace=live,
            horizon=spec.trainer.horizon,
            screenshot=teacher.screenshot,
            **extra,
        )

    def setup(self, spec: RunSpec, env: EnvBase, script):
        """The env (with what the teacher needs appended) and the teacher of the run ``spec``
        (a person steers through the mapping its teacher names, :func:`person_mapping`)."""
        teacher = spec.teacher
        assert teacher is not None
        if teacher.kind == "script":
            return env, script
        if teacher.kind == "simulated-human":
            person = simulated_person(spec, env, script, env.action_spec)
            env.append_transform(person.make_tensordict_primer())
            return env, person
        self.session = self.open_session(TeachingSession, spec, env, script)
        return self.session.attach_env(env), self.session.teacher

    def attach(self, trainer) -> None:
        """Gives the run's session its trainer (a person's ESC stops the run; training shows
        in the view)."""
        if self.session is not None:
            self.session.attach_trainer(trainer)

    def finish_run(self) -> None:
        """After a run: closes its recording; :attr:`stopped` tells if the person quit."""
        if self.session is not None:
            self.stopped = self.session.teacher.quit_requested
            self.session.close()
            if self.session.pacing is not None and self.session.pacing.periods:
                drift = self.session.pacing.drift()
                print(
                    f"real time: {drift['steps']} steps, mean period "
                    f"{1000 * drift['mean_period_s']:.1f} ms (target "
                    f"{1000 * drift['target_period_s']:.1f}), {100 * drift['late_share']:.0f}% late"
                )

    def close(self) -> None:
        """Closes the window (saving the screenshot) and the device."""
        if self.session is not None and self.session.view is not None:
            self.session.view.close_window()
        if self.device is not None:
            self.device.close()
