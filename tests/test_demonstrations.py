"""Demonstrations in: rows read back from a run's record, its LeRobot and Minari exports, and
foreign data; checked against the env; and the warm start: a run seeded from another run's
teacher-only episode 0, that episode skipped, aggregates the same rows and fits the same
learner as that run did after episode 0 (real runs through the real collector)."""

import shutil
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_upms import keys
from torchrl_upms.cli.recipes import lane
from torchrl_upms.config import BackendConfig
from torchrl_upms.data import export, load_record
from torchrl_upms.data.demonstrations import load_demonstrations
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.modules.models import make_camera_learner, make_state_learner
from torchrl_upms.trainers.trainer import InteractiveTrainer

pytest.importorskip("pyarrow")  # the data extra (CI installs it)

NUM_ENVS, HORIZON = 3, 24


def trainer(ckpt: Path, obs: str, algorithm: str = "upms", demos=None, **kw):
    torch.manual_seed(0)
    env = make_env("lane", "udem1", num_envs=NUM_ENVS, obs=obs, seed=0)
    learner = make_state_learner(7) if obs == "state" else make_camera_learner()
    return InteractiveTrainer(
        env,
        make_teacher("lane", "udem1"),
        learner,
        algorithm,
        horizon=HORIZON,
        epochs=2,
        log_dir=str(ckpt.parent / "logs"),
        checkpoint_dir=str(ckpt),
        progress=False,
        fit_rng="episode",
        demonstrations=demos,
        backend=BackendConfig(max_frames_per_batch=24),  # episodes in 3 batches
        **{"episodes": 1, **kw},
    )


def run(t: InteractiveTrainer, resume: bool = False) -> InteractiveTrainer:
    try:
        t.rows = t.train(resume=resume)
    finally:
        t.close()
    return t


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """Runs of one teacher-only episode 0 (state and camera), and their exports."""
    root = tmp_path_factory.mktemp("demos")
    out = {}
    for obs in ("state", "camera"):
        t = run(trainer(root / obs, obs))
        out[obs] = {
            "trainer": t,
            "record": root / obs,
            "lerobot": export(root / obs, root / f"{obs}-lerobot", format="lerobot"),
            "minari": export(root / obs, root / f"{obs}-minari", format="minari"),
        }
    return out


def same_rows(a: TensorDict, b: TensorDict) -> None:
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert torch.equal(a.get(key), b.get(key)), key


class TestLoad:
    @pytest.mark.parametrize("source", ["record", "lerobot", "minari"])
    def test_aggregated_rows_are_the_runs_own(self, sources, source):
        t = sources["state"]["trainer"]
        rows = load_demonstrations(sources["state"][source], ["observation"])
        stored = t.dataset.all().exclude("index")
        same_rows(rows, stored)

    @pytest.mark.parametrize("source", ["record", "lerobot", "minari"])
    def test_self_labels_come_back_as_self_labels(self, tmp_path, source):
        t = run(trainer(tmp_path / "sl", "state", "upms-ne-sl", episodes=2))
        path = tmp_path / "sl"
        if source != "record":
            path = export(path, tmp_path / "exp", format=source)
        rows = load_demonstrations(path, ["observation"], label="aggregated")
        stored = t.dataset.all().exclude("index")
        assert int(stored["label_source"].sum()) > 0  # the learner labelled some rows
        same_rows(rows, stored)

    @pytest.mark.parametrize("source", ["record", "lerobot", "minari"])
    @pytest.mark.parametrize("label", ["teacher", "intervention", "executed"])
    def test_each_label_choice(self, sources, source, label):
        steps = load_record(sources["state"]["record"]).steps()
        rows = load_demonstrations(sources["state"][source], ["observation"], label=label)
        queried = steps.get(keys.TEACHER_QUERIED).reshape(-1)
        acted = steps.get(keys.MIX_SOURCE).reshape(-1) == keys.SOURCE_TEACHER
        keep = {"teacher": queried, "intervention": acted, "executed": torch.ones_like(acted)}
        keep = keep[label]
        target = steps.get(keys.TEACHER_ACTION if label == "teacher" else keys.ACTION)
        assert len(rows) == int(keep.sum())
        assert torch.equal(rows["label"], target[keep].float())
        assert torch.equal(rows["observation"], steps.get(keys.OBSERVATION)[keep])

    def test_episode_filter(self, sources):
        path = sources["state"]["lerobot"]
        assert len(load_demonstrations(path, ["observation"], episodes=[0])) == NUM_ENVS * HORIZON
        with pytest.raises(ValueError, match="No demonstration row"):
            load_demonstrations(path, ["observation"], episodes=[5])

    def test_foreign_lerobot_without_teacher_columns(self, sources, tmp_path):
        """A LeRobot dataset with only the executed action and the intervention flag (as
        LeRobot's own DAgger rollouts): ``auto`` reads the intervention frames."""
        import pyarrow.parquet as pq

        foreign = tmp_path / "foreign"
        shutil.copytree(sources["state"]["lerobot"], foreign)
        data = foreign / "data/chunk-000/file-000.parquet"
        table = pq.read_table(data)
        keep = [c for c in table.column_names if not c.startswith("complementary_info")]
        pq.write_table(table.select(keep), data)
        rows = load_demonstrations(foreign, ["observation"])
        steps = load_record(sources["state"]["record"]).steps()
        assert len(rows) == int((steps.get(keys.MIX_SOURCE) == 0).sum())
        with pytest.raises(ValueError, match=r"label='teacher' reads .*'queried'"):
            load_demonstrations(foreign, ["observation"], label="teacher")

    def test_camera_through_the_video_within_codec_error(self, sources):
        rows = load_demonstrations(sources["camera"]["lerobot"], ["pixels"])
        stored = sources["camera"]["trainer"].dataset.all()
        assert torch.equal(rows["label"], stored["label"])
        error = (rows["pixels"].float() - stored["pixels"].float()).abs()
        assert error.mean() < 5.0  # H.264 with 4:2:0 chroma, as the export's own test


class TestWarmStart:
    @pytest.mark.parametrize(
        "obs,source,algorithm",
        [
            ("state", "lerobot", "upms"),
            ("state", "minari", "hg-dagger"),
            ("camera", "minari", "upms"),
            ("camera", "record", "dropout-dagger"),
        ],
    )
    def test_same_rows_and_weights_after_the_first_fit(
        self, sources, tmp_path, obs, source, algorithm
    ):
        a = sources[obs]["trainer"] if algorithm == "upms" else None
        if a is None:  # a teacher-only episode 0 under this algorithm, and its source
            a = run(trainer(tmp_path / "a", obs, algorithm))
            path = {"record": tmp_path / "a"}.get(source)
            path = path or export(tmp_path / "a", tmp_path / "exp", format=source)
        else:
            path = sources[obs][source]
        demos = load_demonstrations(path, a.learner.in_keys, episodes=[0])
        b = run(trainer(tmp_path / "b", obs, algorithm, demos, skip_first_episode=True))
        same_rows(a.dataset.all(), b.dataset.all())
        wa, wb = a.learner.state_dict(), b.learner.state_dict()
        assert all(torch.equal(wa[k], wb[k]) for k in wa)
        assert b.rows[0]["frames"] == 0 and b.rows[0]["demonstrations"] == len(demos)
        assert b.rows[0]["interventions"] == 0

    def test_demonstrations_before_a_collected_episode_and_resume(self, sources, tmp_path):
        demos = load_demonstrations(sources["state"]["record"], ["observation"])
        full = run(trainer(tmp_path / "full", "state", "upms", demos, episodes=2))
        assert full.rows[0]["rows_added"] == len(demos) + NUM_ENVS * HORIZON
        assert len(full.dataset) == full.rows[-1]["dataset_size"]
        first = run(trainer(tmp_path / "part", "state", "upms", demos, episodes=1))
        resumed = run(trainer(tmp_path / "part", "state", "upms", demos, episodes=2), True)
        assert len(first.dataset) + resumed.rows[1]["rows_added"] == len(resumed.dataset)
        same_rows(full.dataset.all(), resumed.dataset.all())  # the demos once, nothing lost


class TestBadInput:
    def test_shapes_named_with_the_envs(self, sources, tmp_path):
        demos = load_demonstrations(sources["state"]["record"], ["observation"])
        demos["label"] = torch.zeros(len(demos), 3)
        with pytest.raises(ValueError, match=r"'label' has shape \[3\] .* action spec says \[2\]"):
            trainer(tmp_path / "x", "state", demos=demos)
        demos = load_demonstrations(sources["state"]["record"], ["observation"])
        demos["observation"] = torch.zeros(len(demos), 5)
        with pytest.raises(ValueError, match=r"'observation' has shape \[5\].*says \[7\]"):
            trainer(tmp_path / "x", "state", demos=demos)

    def test_missing_key_and_wrong_kind(self, sources, tmp_path):
        with pytest.raises(KeyError, match="has no observation 'pixels'"):
            load_demonstrations(sources["state"]["record"], ["pixels"])
        with pytest.raises(KeyError, match="no feature for the learner's 'pixels'"):
            load_demonstrations(sources["state"]["lerobot"], ["pixels"])
        with pytest.raises(KeyError, match=r"lack \['observation'\]"):
            trainer(tmp_path / "x", "state", demos=TensorDict({"label": torch.zeros(2, 2)}, [2]))
        pixels = load_demonstrations(sources["camera"]["record"], ["pixels"])
        pixels["pixels"] = pixels["pixels"].float()
        with pytest.raises(ValueError, match="'pixels' is torch.float32; the env's"):
            trainer(tmp_path / "x", "camera", demos=pixels)
        with pytest.raises(TypeError, match="demonstrations"):
            trainer(tmp_path / "x", "state", demos={"observation": 1})

    def test_non_finite_label_and_unknown_choice(self, sources, tmp_path):
        demos = load_demonstrations(sources["state"]["record"], ["observation"])
        demos["label"][4, 0] = float("nan")
        with pytest.raises(ValueError, match="not finite at row 4"):
            trainer(tmp_path / "x", "state", demos=demos)
        with pytest.raises(ValueError, match="Unknown label 'best'"):
            load_demonstrations(sources["state"]["record"], ["observation"], label="best")
        with pytest.raises(FileNotFoundError, match="No demonstrations at"):
            load_demonstrations(tmp_path / "nothing", ["observation"])

    def test_skip_needs_demonstrations(self, tmp_path):
        with pytest.raises(ValueError, match="skip_first_episode needs demonstrations"):
            trainer(tmp_path / "x", "state", skip_first_episode=True)


class TestCommandLine:
    def test_demos_flag_warm_starts_the_recipe(self, sources, tmp_path, capsys):
        flags = [
            "--obs",
            "state",
            "--num-envs",
            str(NUM_ENVS),
            "--horizon",
            str(HORIZON),
            "--episodes",
            "2",
            "--epochs",
            "1",
            "--threads",
            "1",
            "--eval-envs",
            "1",
            "--out",
            str(tmp_path / "out"),
        ]
        lane.main(
            [
                *flags,
                "--demos",
                str(sources["state"]["minari"]),
                "--skip-first-episode",
                "--demos-episodes",
                "0",
            ]
        )
        import csv

        with open(tmp_path / "out/checkpoints/upms-seed0/metrics.csv") as f:
            rows = list(csv.DictReader(f))
        n = NUM_ENVS * HORIZON  # episode 0: the demonstrations, no step
        assert [rows[0][k] for k in ("teacher_steps", "learner_steps", "dataset_size")] == [
            "0",
            "0",
            str(n),
        ]
        assert int(rows[1]["teacher_steps"]) + int(rows[1]["learner_steps"]) == n

    @pytest.mark.parametrize(
        "extra,message",
        [
            (["--skip-first-episode"], "--skip-first-episode needs --demos"),
            (["--demos", "nowhere"], "--demos: No demonstrations at nowhere"),
            (["--demos", "DEMOS", "--demos-episodes", "a"], "--demos-episodes: must be integers"),
            (["--demos", "DEMOS", "--obs", "camera"], "no feature for the learner's 'pixels'"),
        ],
    )
    def test_bad_flags_exit_2_in_one_line(self, sources, tmp_path, capsys, extra, message):
        extra = [str(sources["state"]["lerobot"]) if e == "DEMOS" else e for e in extra]
        with pytest.raises(SystemExit) as exit_:
            lane.main(["--episodes", "1", "--horizon", "4", "--out", str(tmp_path), *extra])
        assert exit_.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert message in err[-1] and "Traceback" not in "".join(err)
