"""The human teacher, headless: real pygame events (SDL's dummy video driver), real envs, the
real trainer. The X server test (a real window, real key presses) is test_human_xvfb.py."""

import json
import math
import os

os.environ["SDL_VIDEODRIVER"] = "dummy"  # before pygame starts: a surface and an event queue
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Unbounded

from torchrl_upms import keys
from torchrl_upms.config import BackendConfig
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.human.flaws import HumanFlaws, delay_in_steps
from torchrl_upms.human.gamepad import NO_GAMEPAD, GamepadInput, GamepadLayout
from torchrl_upms.human.input import InputRecorder, InputState, ScriptedInput
from torchrl_upms.human.keyboard import PANDA_KEYS, KeyboardInput
from torchrl_upms.human.mapping import AxisBinding, CommandMapping, dead_zone
from torchrl_upms.human.pacing import RealTimePacing, env_frame_rate
from torchrl_upms.human.pygame_window import import_pygame
from torchrl_upms.human.session import TeachingSession, make_input
from torchrl_upms.human.simulated import SimulatedHuman
from torchrl_upms.human.teacher import HumanTeacher
from torchrl_upms.human.view import LiveView
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.modules.teachers import GatedTeacher
from torchrl_upms.trainers.trainer import InteractiveTrainer

pygame = import_pygame()


def post(*events):
    for kind, key in events:
        pygame.event.post(pygame.event.Event(kind, key=key))


@pytest.fixture
def keyboard():
    device = KeyboardInput()  # opens the (dummy) window
    pygame.event.clear()
    yield device
    pygame.event.clear()


class PostingKeyboard(KeyboardInput):
    """The real keyboard device, with real pygame events posted just before chosen polls."""

    def __init__(self, schedule: dict[int, list]):
        super().__init__()
        pygame.event.clear()
        self.schedule, self.count = schedule, 0

    def poll(self):
        post(*self.schedule.get(self.count, []))
        self.count += 1
        return super().poll()


DOWN, UP = pygame.KEYDOWN, pygame.KEYUP


# --------------------------------------------------------------------------- input
class TestInputState:
    @pytest.mark.parametrize(
        "kwargs, match",
        [
            ({"command": (0.0, float("nan"))}, r"\[-1, 1\]"),
            ({"command": (1.5, 0.0)}, r"\[-1, 1\]"),
            ({"presses": -1}, "presses"),
        ],
    )
    def test_bad_values_are_named(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            InputState(**kwargs)

    def test_json_round_trip(self):
        state = InputState((0.25, -1.0), takeover=True, presses=2, pause=False, quit=True)
        assert InputState.from_dict(json.loads(state.to_json())) == state

    def test_unknown_field_is_named(self):
        with pytest.raises(ValueError, match="trigger"):
            InputState.from_dict({"trigger": 1})


class TestScriptedInput:
    @pytest.mark.parametrize("when_done, quit", [("quit", True), ("neutral", False)])
    def test_past_the_end(self, when_done, quit):
        script = ScriptedInput([InputState(takeover=True)], when_done=when_done)
        assert script.poll().takeover
        assert [script.poll().quit for _ in range(3)] == [quit] * 3
        assert script.polls == 4

    def test_hold_span(self):
        script = ScriptedInput.hold(range(3, 6), command=(1.0, 0.0), total=8)
        states = [script.poll() for _ in range(8)]
        assert [s.takeover for s in states] == [i in (3, 4, 5) for i in range(8)]
        assert states[4].command == (1.0, 0.0) and states[6].command == (0.0, 0.0)

    def test_recording_replays_poll_for_poll(self, tmp_path):
        source = ScriptedInput(
            [InputState((0.1 * i - 0.5, 0.0), takeover=i % 3 == 0, presses=i % 2) for i in range(9)]
        )
        recorder = InputRecorder(source, tmp_path / "in.jsonl")
        recorded = [recorder.poll() for _ in range(9)]
        recorder.close()
        replay = ScriptedInput.from_file(tmp_path / "in.jsonl")
        assert [replay.poll() for _ in range(9)] == recorded

    def test_missing_and_corrupt_recordings_are_named(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="nope.jsonl"):
            ScriptedInput.from_file(tmp_path / "nope.jsonl")
        bad = tmp_path / "bad.jsonl"
        bad.write_text(InputState().to_json() + "\n{not json\n")
        with pytest.raises(ValueError, match=r"bad.jsonl:2"):
            ScriptedInput.from_file(bad)


class TestKeyboardInput:
    def test_takeover_press_and_release(self, keyboard):
        assert not keyboard.poll().takeover
        post((DOWN, pygame.K_SPACE))
        state = keyboard.poll()
        assert state.takeover and state.presses == 1
        held = keyboard.poll()  # still held: no new press
        assert held.takeover and held.presses == 0
        post((UP, pygame.K_SPACE))
        assert not keyboard.poll().takeover

    @pytest.mark.parametrize(
        "pressed, command",
        [
            ([pygame.K_LEFT], (-1.0, 0.0)),
            ([pygame.K_d], (1.0, 0.0)),
            ([pygame.K_UP, pygame.K_a], (-1.0, 1.0)),
            ([pygame.K_s], (0.0, -1.0)),
            ([pygame.K_LEFT, pygame.K_RIGHT], (0.0, 0.0)),
        ],
    )
    def test_arrows_and_wasd(self, keyboard, pressed, command):
        post(*[(DOWN, k) for k in pressed])
        assert keyboard.poll().command == command
        post(*[(UP, k) for k in pressed])
        assert keyboard.poll().command == (0.0, 0.0)

    @pytest.mark.parametrize(
        "pressed, command",
        [
            ([], (0.0, 0.0, 0.0, 0.0)),
            ([pygame.K_UP, pygame.K_s], (0.0, 1.0, -1.0, 0.0)),
            ([pygame.K_LEFT, pygame.K_c], (-1.0, 0.0, 0.0, 1.0)),
            ([pygame.K_w, pygame.K_o], (0.0, 0.0, 1.0, -1.0)),
        ],
    )
    def test_panda_keys_have_four_axes(self, pressed, command):
        device = KeyboardInput(axes=PANDA_KEYS)
        pygame.event.clear()
        post(*[(DOWN, k) for k in pressed])
        assert device.poll().command == command
        post(*[(UP, k) for k in pressed])

    @pytest.mark.parametrize(
        "axes, match",
        [
            ({"left": (-1, 1.0)}, r"axes\['left'\]: the axis must be an int >= 0"),
            ({"nokey": (0, 1.0)}, r"axes\['nokey'\]: 'nokey' is not a pygame key name"),
        ],
    )
    def test_bad_axes_are_named(self, axes, match):
        with pytest.raises(ValueError, match=match):
            KeyboardInput(axes=axes)

    def test_two_taps_between_polls_are_both_counted(self, keyboard):
        post(
            (DOWN, pygame.K_SPACE),
            (UP, pygame.K_SPACE),
            (DOWN, pygame.K_SPACE),
            (UP, pygame.K_SPACE),
        )
        state = keyboard.poll()
        assert state.presses == 2 and not state.takeover

    def test_pause_toggles_and_escape_quits(self, keyboard):
        post((DOWN, pygame.K_p), (UP, pygame.K_p))
        assert keyboard.poll().pause
        post((DOWN, pygame.K_p))
        assert not keyboard.poll().pause
        post((DOWN, pygame.K_ESCAPE))
        assert keyboard.poll().quit
        assert keyboard.poll().quit  # stays asked

    def test_closing_the_window_quits(self, keyboard):
        pygame.event.post(pygame.event.Event(pygame.QUIT))
        assert keyboard.poll().quit


class TestGamepad:
    @pytest.mark.parametrize(
        "axes, buttons, command, takeover",
        [
            ([0.0, 0.0, 0.0, 0.0, -1.0, -1.0], [0] * 11, (0.0, 0.0), False),  # at rest
            ([-0.7, -1.0, 0.0, 0.0, -1.0, 0.8], [0] * 11, (-0.7, 1.0), True),  # RT pulled
            ([0.3, 0.5, 0.0, 0.0, -1.0, -1.0], [0, 0, 0, 0, 0, 1] + [0] * 5, (0.3, -0.5), True),
            ([1.2, 0.0, 0.0, 0.0, -1.0, -0.2], [0] * 11, (1.0, 0.0), False),  # clipped; RT light
        ],
    )
    def test_recorded_values(self, axes, buttons, command, takeover):
        assert GamepadLayout().read(axes, buttons) == (command, takeover)

    def test_a_layout_the_pad_lacks_is_named(self):
        with pytest.raises(ValueError, match="4 axes"):
            GamepadLayout().read([0.0] * 4, [0] * 11)

    def test_no_gamepad_connected(self):
        pygame.joystick.init()
        assert pygame.joystick.get_count() == 0  # none on these machines
        with pytest.raises(RuntimeError, match="--input keyboard") as err:
            GamepadInput()
        assert str(err.value) == NO_GAMEPAD
        with pytest.raises(RuntimeError, match="No gamepad"):
            make_input("gamepad")

    def test_unknown_input(self):
        with pytest.raises(ValueError, match="joystick"):
            make_input("joystick")


class TestCommandMapping:
    @pytest.mark.parametrize(
        "command, action",
        [
            ((0.0, 0.0), [0.5, 0.0]),  # no key: cruise, straight
            ((0.0, 1.0), [1.0, 0.0]),
            ((0.0, -1.0), [0.0, 0.0]),  # down: stop
            ((1.0, 0.0), [0.5, -1.0]),  # right turns right (omega < 0)
            ((-1.0, 0.5), [0.5 + 0.5 * (0.4 / 0.9), 1.0]),  # dead zone 0.1 rescaled
        ],
    )
    def test_lane(self, command, action):
        assert torch.allclose(CommandMapping.lane(cruise=0.5)(command), torch.tensor(action))

    @pytest.mark.parametrize(
        "command, action",
        [
            ((0.0, 0.0), [0.0, 0.0, 0.0]),
            ((-1.0, 1.0), [-1.0, 1.0, 0.0]),
            ((0.0, -1.0), [0.0, 0.0, 0.8]),
        ],
    )
    def test_car_racing(self, command, action):
        assert torch.allclose(CommandMapping.car_racing()(command), torch.tensor(action))

    @pytest.mark.parametrize(
        "command, action",
        [
            ((0.0, 0.0, 0.0, 0.0), [0.0, 0.0, 0.0, 1.0]),  # still, the gripper left as is
            ((0.0, 1.0, 0.0, 0.0), [1.0, 0.0, 0.0, 1.0]),  # forward: +x, away from the robot
            ((1.0, 0.0, -1.0, 1.0), [0.0, -1.0, -1.0, 2.0]),  # right (-y), down, closing
            ((-1.0, 0.0, 0.0, -1.0), [0.0, 1.0, 0.0, 0.0]),  # left (+y), opening
            ((0.0, 0.0), [0.0, 0.0, 0.0, 1.0]),  # a two-axis device: no z, no gripper
        ],
    )
    def test_panda(self, command, action):
        assert torch.equal(CommandMapping.panda()(command), torch.tensor(action))

    def test_any_bounded_box_with_inversion_and_scale(self):
        spec = Bounded(torch.tensor([0.0, -2.0]), torch.tensor([1.0, 2.0]), shape=(2,))
        mapping = CommandMapping.for_box(spec, invert=(False, True), scale=0.5, dead_zone=0.0)
        assert torch.allclose(mapping((0.0, 0.0)), torch.tensor([0.5, 0.0]))
        assert torch.allclose(mapping((1.0, 1.0)), torch.tensor([0.75, -1.0]))

    def test_dead_zone(self):
        assert dead_zone(torch.tensor([0.09, -0.1, 1.0]), 0.1).tolist() == [0.0, 0.0, 1.0]

    @pytest.mark.parametrize(
        "make, error, match",
        [
            (lambda: CommandMapping.for_box(Unbounded(shape=(2,))), TypeError, "Bounded"),
            (
                lambda: CommandMapping([AxisBinding(0)], [0.0, 0.0], [1.0, 1.0]),
                ValueError,
                "1 bindings",
            ),
            (lambda: AxisBinding(0, part="up"), ValueError, "part"),
            (lambda: AxisBinding(0, scale=math.nan), ValueError, "scale"),
            (lambda: CommandMapping.lane(dead_zone=1.0), ValueError, "dead_zone"),
        ],
    )
    def test_bad_mappings_are_named(self, make, error, match):
        with pytest.raises(error, match=match):
            make()


# --------------------------------------------------------------------------- teacher
def human(device, **kwargs):
    return HumanTeacher(device, CommandMapping.lane(cruise=0.5), **kwargs)


class TestHumanTeacher:
    def test_uncertainty_is_exactly_zero_while_space_is_held(self, keyboard):
        teacher = human(keyboard)
        td = TensorDict({}, [1])
        schedule = [[], [(DOWN, pygame.K_SPACE)], [], [(UP, pygame.K_SPACE)], []]
        seen = []
        for events in schedule:
            post(*events)
            seen.append(teacher.uncertainty_step(td)["teacher", "uncertainty"].item())
        assert seen == [math.inf, 0.0, 0.0, math.inf, math.inf]

    def test_commands_become_actions(self, keyboard):
        teacher = human(keyboard)
        td = TensorDict({}, [1])
        post((DOWN, pygame.K_SPACE), (DOWN, pygame.K_RIGHT), (DOWN, pygame.K_UP))
        teacher.uncertainty_step(td)
        assert teacher.action_step(td)["teacher", "action"].tolist() == [[1.0, -1.0]]

    def test_toggle_mode(self):
        presses = [0, 1, 0, 0, 1, 2, 0]
        device = ScriptedInput([InputState(presses=p, takeover=p > 0) for p in presses])
        teacher = human(device, takeover="toggle")
        td = TensorDict({}, [1])
        active = [
            bool(teacher.uncertainty_step(td)["teacher", "uncertainty"] == 0) for _ in presses
        ]
        assert active == [False, True, True, True, False, False, False]

    def test_pause_waits_and_quit_calls_back_once(self):
        states = [InputState(pause=True)] * 3 + [InputState(takeover=True), InputState(quit=True)]
        paused, stopped = [], []
        teacher = human(ScriptedInput(states), on_pause=paused.append)
        teacher.on_quit(lambda: stopped.append(1))
        td = TensorDict({}, [1])
        assert teacher.uncertainty_step(td)["teacher", "uncertainty"].item() == 0.0
        assert len(paused) == 3 and teacher.polls == 1  # three paused polls, one step
        assert teacher.uncertainty_step(td)["teacher", "uncertainty"].item() == math.inf
        teacher.uncertainty_step(td)
        assert teacher.quit_requested and stopped == [1]

    def test_a_batched_env_needs_env_index(self):
        teacher = human(ScriptedInput([]))
        with pytest.raises(ValueError, match="env_index"):
            teacher.uncertainty_step(TensorDict({}, [3]))
        with pytest.raises(ValueError, match="env_index=5"):
            human(ScriptedInput([]), env_index=5).uncertainty_step(TensorDict({}, [3]))

    def test_env_index_drives_one_robot_and_others_the_rest(self):
        env = make_env("lane", "loop_empty", num_envs=3, obs="state", seed=0)
        script = make_teacher("lane", "loop_empty")
        device = ScriptedInput([InputState((1.0, 0.0), takeover=True)])
        teacher = human(device, env_index=1, others=script)
        td = env.reset()
        u = teacher.uncertainty_step(td)["teacher", "uncertainty"].squeeze(-1)
        assert u[1] == 0.0
        assert torch.equal(
            u[[0, 2]],
            script.uncertainty_step(td.clone())["teacher", "uncertainty"].squeeze(-1)[[0, 2]],
        )
        actions = teacher.action_step(td.clone())["teacher", "action"]
        assert actions[1].tolist() == [0.5, -1.0]
        assert torch.allclose(actions[[0, 2]], script.pursue(td)[[0, 2]])
        alone = human(ScriptedInput([InputState()]), env_index=0)
        alone.uncertainty_step(td)
        with pytest.raises(ValueError, match="others="):
            alone.action_step(td)

    def test_bad_arguments(self):
        with pytest.raises(ValueError, match="takeover"):
            human(ScriptedInput([]), takeover="press")
        with pytest.raises(ValueError, match="env_index"):
            human(ScriptedInput([]), env_index=-1)


# --------------------------------------------------------------------------- simulated
def script_teacher():
    """Wants control wherever observation[0] > 0; its action is the observation."""
    return GatedTeacher(
        lambda td: td["observation"], lambda td: td["observation"][..., :1] > 0, sticky=False
    )


class TestSimulatedHuman:
    def run(self, human, gates, steps):
        td = TensorDict({"observation": torch.zeros(1, 1)}, [1])
        spec = human.make_tensordict_primer() if human.memory.keys() else None
        if spec is not None:
            for key, leaf in spec.primers.items(True, True):
                td.set(key, leaf.zero((1,)))
        out = []
        for t in range(steps):
            td.set("observation", torch.tensor([[float(gates[t])]]))
            human.uncertainty_step(td)
            out.append(
                (
                    bool(human.gate(td)),
                    td["teacher", "uncertainty"].item(),
                    human.action_step(td.clone())["teacher", "action"].item(),
                )
            )
            if "next" in td.keys():
                td.update(td.pop("next"))
        return out

    @pytest.mark.parametrize("reads", [False, True])
    def test_reads_the_learner_action_as_its_script(self, reads):
        """A gate on the learner's action (EGPO's): the mixing policy must run the learner
        before the human's uncertainty step, as it does for the script."""
        script = script_teacher()
        script.reads_learner_action = reads
        human = SimulatedHuman(script, action_dim=1, delay_steps=1)
        assert human.reads_learner_action is reads

    @pytest.mark.parametrize("delay", [0, 1, 4])
    def test_reaction_delay_is_exact(self, delay):
        gates = [0, 0, 1, 1, 1, 0, 0, 0, 0, 0, 0]
        out = self.run(SimulatedHuman(script_teacher(), action_dim=1, delay_steps=delay), gates, 11)
        expected = [bool(gates[t - delay]) if t >= delay else False for t in range(11)]
        assert [g for g, _, _ in out] == expected
        assert [u for _, u, _ in out] == [0.0 if e else math.inf for e in expected]

    def test_motor_delay_is_exact(self):
        values = [0.1 * t for t in range(8)]
        out = self.run(
            SimulatedHuman(script_teacher(), action_dim=1, action_delay_steps=3), values, 8
        )
        assert [a for _, _, a in out] == pytest.approx([0.0, 0.0, 0.0] + values[:5])

    def test_lapses_silence_it_and_are_seeded(self):
        def lapsing(seed):
            h = SimulatedHuman(
                script_teacher(), action_dim=1, lapse_prob=0.05, lapse_steps=10, seed=seed
            )
            return [g for g, _, _ in self.run(h, [1] * 400, 400)]

        first = lapsing(3)
        assert first == lapsing(3) and first != lapsing(4)
        off = first.count(False)
        assert 0 < off < 400 and off % 10 == 0 or first[-1] is False  # whole lapses (or a cut one)

    def test_noise_is_clipped_to_the_spec(self):
        spec = Bounded(-0.2, 0.2, shape=(1,))
        h = SimulatedHuman(script_teacher(), action_dim=1, noise_std=1.0, action_spec=spec)
        actions = [a for _, _, a in self.run(h, [0.0] * 50, 50)]
        assert max(actions) == pytest.approx(0.2) and min(actions) == pytest.approx(-0.2)

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            ({"delay_steps": -1}, "delay_steps"),
            ({"noise_std": float("nan")}, "noise_std"),
            ({"lapse_prob": 1.5}, "lapse_prob"),
            ({"lapse_prob": 0.1}, "lapse_steps >= 1"),
            ({"action_dim": 0}, "action_dim"),
        ],
    )
    def test_bad_arguments_are_named(self, kwargs, match):
        kwargs = {"action_dim": 1, **kwargs}
        with pytest.raises(ValueError, match=match):
            SimulatedHuman(script_teacher(), **kwargs)

    def test_flaws_in_seconds(self):
        with pytest.raises(ValueError, match="reaction_delay"):
            HumanFlaws(reaction_delay=-0.1)
        with pytest.raises(ValueError, match="frame_rate"):
            delay_in_steps(0.3, 0.0)
        assert delay_in_steps(0.3, 30.0) == 9

    def test_needs_its_primer(self):
        h = SimulatedHuman(script_teacher(), action_dim=1, delay_steps=2)
        with pytest.raises(KeyError, match="make_tensordict_primer"):
            h.uncertainty_step(TensorDict({"observation": torch.ones(1, 1)}, [1]))

    def test_a_resumed_run_draws_the_same_noise(self, tmp_path):
        """The noise generator is checkpointed: resumed == uninterrupted, label for label."""

        def trainer(ckpt, episodes):
            torch.manual_seed(0)
            env = make_env("lane", "udem1", num_envs=2, obs="state", seed=0)
            human = SimulatedHuman(
                make_teacher("lane", "udem1"),
                action_dim=2,
                noise_std=0.2,
                seed=3,
                action_spec=env.action_spec,
            )
            return InteractiveTrainer(
                env,
                human,
                make_state_learner(7),
                "supervised",
                episodes=episodes,
                horizon=16,
                epochs=1,
                checkpoint_dir=str(ckpt),
                log_dir=str(tmp_path / "logs"),
                progress=False,
            )

        full = trainer(tmp_path / "full", 3)
        full.train()
        full.close()
        first = trainer(tmp_path / "cut", 2)
        first.train()
        first.close()
        resumed = trainer(tmp_path / "cut", 3)
        resumed.train(resume=True)
        resumed.close()
        assert torch.equal(resumed.dataset.all()["label"], full.dataset.all()["label"])

    def test_late_takeover_through_the_trainer(self, tmp_path):
        """hg-dagger with the lane teacher, and the same teacher 9 steps late: the late one
        takes over later, so the learner drifts further (more penalty steps, never fewer)."""
        results = {}
        for delay in (0, 9):
            torch.manual_seed(0)
            env = make_env("lane", "udem1", num_envs=4, obs="state", seed=0)
            teacher = SimulatedHuman(make_teacher("lane", "udem1"), action_dim=2, delay_steps=delay)
            if delay:
                env.append_transform(teacher.make_tensordict_primer())
            trainer = InteractiveTrainer(
                env,
                teacher,
                make_state_learner(7),
                "hg-dagger",
                episodes=2,
                horizon=128,
                epochs=1,
                log_dir=str(tmp_path / str(delay)),
                progress=False,
            )
            rows = trainer.train()
            trainer.close()
            results[delay] = rows[1]
        assert results[0]["interventions"] > 0 and results[9]["interventions"] > 0
        assert results[9]["penalties"] >= results[0]["penalties"]


# --------------------------------------------------------------------------- view, pacing
def lit_pixels(surface) -> int:
    array = pygame.surfarray.array3d(surface)
    return int((array.sum(-1) > 100).sum())


class TestLiveView:
    def test_draws_camera_topdown_and_who_drives(self, tmp_path):
        env = make_env("lane", "udem1", num_envs=1, obs="camera", seed=0)
        view = LiveView(horizon=10)
        env.append_transform(view)
        td = env.reset()
        td.set("action", torch.zeros(1, 2))
        td.set(keys.MIX_SOURCE, torch.tensor([[keys.SOURCE_TEACHER]]))
        td.set(keys.MIX_ALPHA_LEARNER, torch.tensor([[0.7]]))
        td.set(keys.TEACHER_QUERIED, torch.tensor([[True]]))
        env.step(td)
        assert view.step == 1 and view.interventions == 1
        screen = view.screen
        assert lit_pixels(screen) > 10_000  # the camera and the map are drawn
        x, y = 20, 240 + 12  # inside the "who drives" badge
        assert tuple(screen.get_at((x, y)))[:3] == (255, 150, 20)  # the teacher's colour
        view.episode = 1
        path = view.save(tmp_path / "shot.png")
        assert lit_pixels(pygame.image.load(str(path))) > 10_000

    def test_training_and_pause_screens(self):
        view = LiveView()
        view.show_training(5, 10)
        view.show_paused()
        assert lit_pixels(view.screen) > 500


class TestPacing:
    def test_records_periods_and_restarts_at_reset(self):
        env = make_env("lane", "loop_empty", num_envs=1, obs="state", seed=0)
        pacing = RealTimePacing(env_frame_rate(env) * 10)  # 300 Hz: a quick test
        env.append_transform(pacing)
        env.rollout(6)
        env.rollout(6)
        assert len(pacing.periods) == 10  # 5 per rollout: a reset restarts the clock
        assert pacing.drift()["target_period_s"] == pytest.approx(1 / 300)

    @pytest.mark.parametrize("rate", [0, -30.0, float("nan"), float("inf")])
    def test_bad_frame_rates(self, rate):
        with pytest.raises(ValueError, match="frame_rate"):
            RealTimePacing(rate)

    def test_frame_rates_of_the_envs(self):
        assert env_frame_rate(make_env("lane", "loop_empty", num_envs=1, obs="state")) == 30.0


# --------------------------------------------------------------------------- integration
def teaching_run(
    tmp_path, device, *, episodes=3, horizon=32, resume=False, record=True, algorithm="hg-dagger"
):
    torch.manual_seed(0)
    session = TeachingSession(
        device,
        CommandMapping.lane(),
        record_to=tmp_path / "inputs.jsonl" if record else None,
        view=True,
        pace=False,
        horizon=horizon,
    )
    env = session.attach_env(make_env("lane", "udem1", num_envs=1, obs="state", seed=0))
    trainer = InteractiveTrainer(
        env,
        session.teacher,
        make_state_learner(7),
        algorithm,
        episodes=episodes,
        horizon=horizon,
        epochs=1,
        log_dir=str(tmp_path / "logs"),
        progress=False,
        checkpoint_dir=str(tmp_path / "ckpt"),
        backend=BackendConfig(max_frames_per_batch=1),
    )
    session.attach_trainer(trainer)
    try:
        rows = trainer.train(resume=resume)
    finally:
        trainer.close()
        session.close()
    return rows, trainer, session


class TestTeachingThroughTheTrainer:
    H = 32

    def schedule(self, start, stop):
        """Posted key events: SPACE and LEFT held from poll ``start`` to ``stop`` of episode 1
        (the collector's first call and episode 0 take ``H + 1`` polls)."""
        base = self.H + 1
        return {
            base + start: [(DOWN, pygame.K_SPACE), (DOWN, pygame.K_LEFT)],
            base + stop: [(UP, pygame.K_SPACE), (UP, pygame.K_LEFT)],
        }

    def test_queries_only_during_takeover(self, tmp_path):
        rows, trainer, _ = teaching_run(tmp_path, PostingKeyboard(self.schedule(5, 17)), episodes=2)
        # Episode 0 is the teacher's, but nobody held SPACE: nothing is a label.
        assert rows[0]["teacher_steps"] == self.H and rows[0]["interventions"] == 0
        assert rows[1]["interventions"] == 12 == rows[1]["teacher_steps"]
        labels = trainer.dataset.all()
        assert (
            int((labels["episode"].reshape(-1) == 1).sum()) == 12
        )  # the takeover steps are aggregated
        assert torch.all(
            labels[labels["episode"].reshape(-1) == 1]["label"][:, 1] == 1.0
        )  # left: omega 1

    def test_escape_ends_cleanly_and_a_resume_continues(self, tmp_path):
        pygame.event.clear()
        schedule = {self.H + 1 + 10: [(DOWN, pygame.K_ESCAPE)]}
        rows, trainer, _ = teaching_run(tmp_path, PostingKeyboard(schedule), episodes=3)
        assert [r["episode"] for r in rows] == [0, 1]
        assert rows[1]["frames"] == 11  # the episode ended at the ESC step
        assert (tmp_path / "ckpt" / "checkpoint").exists()
        size = len(trainer.dataset)
        rows, trainer, _ = teaching_run(
            tmp_path, ScriptedInput([], when_done="neutral"), resume=True
        )
        assert [r["episode"] for r in rows] == [0, 1, 2]
        assert len(trainer.dataset) == size  # episode 2: nobody took over; nothing lost

    def test_a_replayed_recording_gives_the_same_run(self, tmp_path):
        live, _, _ = teaching_run(
            tmp_path / "a", PostingKeyboard(self.schedule(3, 20)), algorithm="upms"
        )
        replay = ScriptedInput.from_file(tmp_path / "a" / "inputs.jsonl")
        again, _, _ = teaching_run(tmp_path / "b", replay, record=False, algorithm="upms")
        assert again == live


class TestTeacherOnlyEpisode:
    """The protocol's episode 0 is the teacher's: a person's steps are labels only where they
    held the takeover (no row carries the no-key command nobody gave)."""

    H = 32
    # Poll 0 is the collector's first call; episode e's steps are polls e * H + 1 .. (e + 1) * H.
    HELD = [*range(4, 12), *range(20, 23), *range(H + 6, H + 10)]

    def held_in(self, episode: int) -> int:
        return sum(episode * self.H < i <= (episode + 1) * self.H for i in self.HELD)

    @pytest.mark.parametrize("algorithm", ["hg-dagger", "dagger", "upms", "upms-sl"])
    def test_only_takeover_steps_are_labelled(self, tmp_path, algorithm):
        source = ScriptedInput.hold(self.HELD, command=(-1.0, 0.0), total=1 + 2 * self.H)
        recorder = InputRecorder(source, tmp_path / "inputs.jsonl")  # a replay of a recording
        for _ in range(1 + 2 * self.H):
            recorder.poll()
        recorder.close()
        replay = ScriptedInput.from_file(tmp_path / "inputs.jsonl")
        rows, trainer, _ = teaching_run(
            tmp_path, replay, episodes=2, horizon=self.H, record=False, algorithm=algorithm
        )
        assert rows[0]["teacher_steps"] == self.H  # the teacher acted on every step
        data = trainer.dataset.all()
        taught = data[data["label_source"].reshape(-1) == 0]
        for episode in (0, 1):
            assert rows[episode]["interventions"] == self.held_in(episode)
            mine = taught[taught["episode"].reshape(-1) == episode]
            assert len(mine) == self.held_in(episode), (episode, len(mine))
        assert self.held_in(0) == 11 and self.held_in(1) == 4
        left = CommandMapping.lane()((-1.0, 0.0))
        assert torch.equal(taught["label"], left.expand(len(taught), 2))  # the command given

    def test_nobody_taking_over_labels_nothing(self, tmp_path):
        rows, trainer, session = teaching_run(
            tmp_path, ScriptedInput([], when_done="neutral"), episodes=1, record=False
        )
        assert rows[0]["teacher_steps"] == self.H
        assert rows[0]["interventions"] == 0 and len(trainer.dataset) == 0
        assert session.view.interventions == 0  # the window counts what the person gave
