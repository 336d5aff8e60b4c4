"""LaneFollowingEnv and PurePursuitTeacher."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_upms import RationalMixPolicy, keys, teacher_state_primer
from torchrl_upms._utils.compiled import CompiledOrEager
from torchrl_upms.envs.lane import keys as lane_keys
from torchrl_upms.envs.lane.env import LaneFollowingEnv
from torchrl_upms.envs.lane.teacher import PurePursuitTeacher
from torchrl_upms.modules.models import make_camera_learner, make_state_learner

MAPS = ["udem1", "loop_empty"]


def route_pose(env, s, offset=0.0, turn=0.0):
    """A pose ``offset`` m right of the route at arc length ``s``, heading turned ``turn``."""
    point, tangent = env.map.route_point(torch.tensor([float(s)]))
    right = torch.stack([-tangent[:, 1], tangent[:, 0]], -1)
    xz = point + offset * right
    angle = torch.atan2(-tangent[:, 1], tangent[:, 0]) + turn
    return torch.cat([xz, angle.unsqueeze(-1)], -1)


def reset_at(env, poses):
    td = TensorDict({lane_keys.START_POSE: poses}, env.batch_size)
    return env.reset(td)


def step_with(env, td, action):
    td["action"] = torch.as_tensor(action, dtype=torch.float32).expand(*env.batch_size, 2)
    return env.step(td)


def drive(teacher):
    def policy(td):
        return td.set("action", teacher(td)[keys.TEACHER_ACTION])

    return policy


class TestSpecs:
    @pytest.mark.parametrize("name", MAPS)
    @pytest.mark.parametrize("obs", ["camera", "state"])
    def test_check_env_specs(self, name, obs):
        check_env_specs(LaneFollowingEnv(name, num_envs=3, obs=obs, seed=0))

    def test_with_primer(self):
        env = TransformedEnv(
            LaneFollowingEnv(num_envs=2, obs="state", seed=0), teacher_state_primer()
        )
        check_env_specs(env)

    @pytest.mark.parametrize(
        "kwargs,error,match",
        [
            ({"map_name": "nowhere"}, ValueError, "Unknown map 'nowhere'.*loop_empty.*udem1"),
            ({"obs": "lidar"}, ValueError, "obs='lidar'.*camera.*state"),
            ({"camera_size": (60,)}, ValueError, r"camera_size.*got \(60,\)"),
            ({"camera_size": (4, 80)}, ValueError, r"camera_size\[0\]"),
            ({"camera_size": (60.0, 80)}, TypeError, r"camera_size\[0\]"),
            ({"respawn": "never"}, ValueError, "respawn='never'.*start.*none"),
            ({"num_envs": 0}, ValueError, "num_envs"),
        ],
    )
    def test_bad_constructor_input(self, kwargs, error, match):
        with pytest.raises(error, match=match):
            LaneFollowingEnv(**kwargs)


class TestDynamicsAndSignals:
    def test_same_seed_same_trajectory(self):
        def run(seed):
            env = LaneFollowingEnv(num_envs=4, obs="state", seed=seed)
            gen = torch.Generator().manual_seed(1)
            td = env.reset()
            poses = []
            for _ in range(30):
                td["action"] = torch.rand(4, 2, generator=gen) * 2 - 1
                _, td = env.step_and_maybe_reset(td)
                poses.append(td[lane_keys.ROBOT_POSE].clone())
            return torch.stack(poses)

        assert torch.equal(run(3), run(3))
        assert not torch.equal(run(3), run(4))

    def test_straight_drive_speed_scale(self):
        env = LaneFollowingEnv("loop_empty", obs="state", seed=0)
        # The top row of loop_empty is straight: start mid-row heading west.
        td = reset_at(env, route_pose(env, 1.0))
        x0 = td[lane_keys.ROBOT_POSE][0, :2].clone()
        for _ in range(10):
            td = step_with(env, td, [0.5, 0.0])["next"]
        travelled = (td[lane_keys.ROBOT_POSE][0, :2] - x0).norm()
        assert travelled.item() == pytest.approx(0.5 * 1.2 * 10 / 30, rel=1e-4)

    def test_positive_omega_turns_left(self):
        env = LaneFollowingEnv("loop_empty", obs="state", seed=0)
        td = reset_at(env, route_pose(env, 1.0))
        a0 = td[lane_keys.ROBOT_POSE][0, 2].clone()
        td = step_with(env, td, [0.0, 0.5])["next"]
        assert (td[lane_keys.ROBOT_POSE][0, 2] - a0).item() == pytest.approx(math.pi / 30, rel=1e-4)

    @pytest.mark.parametrize("offset,turn", [(0.04, 0.0), (-0.04, 0.0), (0.0, 0.2), (0.0, -0.2)])
    def test_sign_convention(self, offset, turn):
        env = LaneFollowingEnv("udem1", obs="state", seed=0)
        td = reset_at(env, route_pose(env, 1.0, offset, turn))  # a straight tile
        dist, angle, dot_dir = td[lane_keys.LANE_POSE][0].tolist()
        # dist > 0: right of the lane curve; angle > 0: heading right of the tangent (turn < 0).
        assert dist == pytest.approx(offset, abs=2e-3)
        assert angle == pytest.approx(-turn, abs=1e-2)  # Bezier vs polyline tangent
        assert dot_dir == pytest.approx(math.cos(turn), abs=1e-3)
        assert td[lane_keys.LANE_ROUTE][0, 1].item() == pytest.approx(offset, abs=2e-3)

    def test_opposite_lane_raises_penalty(self):
        env = LaneFollowingEnv("udem1", num_envs=2, obs="state", seed=0)
        poses = torch.cat([route_pose(env, 1.0, 0.0), route_pose(env, 1.0, -0.2)])
        td = step_with(env, reset_at(env, poses), [0.0, 0.0])
        assert td["next", keys.PENALTY].flatten().tolist() == [False, True]

    def test_wrong_direction_raises_penalty(self):
        env = LaneFollowingEnv("udem1", num_envs=2, obs="state", seed=0)
        poses = torch.cat([route_pose(env, 1.0), route_pose(env, 1.0, 0.0, math.pi)])
        td = step_with(env, reset_at(env, poses), [0.1, 0.0])
        assert td["next", keys.PENALTY].flatten().tolist() == [False, True]

    @pytest.mark.parametrize("name", MAPS)
    def test_leaving_the_road_respawns_at_start(self, name):
        env = LaneFollowingEnv(name, num_envs=2, obs="state", seed=0, respawn="start")
        start = torch.cat([route_pose(env, 2.0, 0.0, -math.pi / 2), route_pose(env, 4.0)])
        td = reset_at(env, start)
        seen = False
        for _ in range(60):
            td = step_with(env, td, [1.0, 0.0])
            nxt = td["next"]
            assert not nxt["terminated"].any()
            if nxt[keys.OUT_OF_BOUNDS][0]:
                seen = True
                torch.testing.assert_close(nxt[lane_keys.ROBOT_POSE][0], start[0])
                assert nxt["reward"][0].item() == -1000.0
                break
            td = nxt
        assert seen
        assert not nxt[keys.OUT_OF_BOUNDS][1]

    def test_leaving_the_road_terminates_without_respawn(self):
        env = LaneFollowingEnv(num_envs=1, obs="state", seed=0, respawn="none")
        td = reset_at(env, route_pose(env, 2.0, 0.0, -math.pi / 2))
        for _ in range(60):
            td = step_with(env, td, [1.0, 0.0])
            if td["next", keys.OUT_OF_BOUNDS].any():
                assert td["next", "terminated"].all() and td["next", "done"].all()
                return
            td = td["next"]
        pytest.fail("never left the road")

    def test_partial_reset_touches_only_masked_envs(self):
        env = LaneFollowingEnv(num_envs=4, obs="state", seed=0)
        td = env.reset()
        for _ in range(5):
            td = step_with(env, td, [0.5, 0.1])["next"]
        before = td[lane_keys.ROBOT_POSE].clone()
        mask = torch.tensor([True, False, True, False]).unsqueeze(-1)
        td["_reset"] = mask
        after = env.reset(td)
        same = (after[lane_keys.ROBOT_POSE] == before).all(-1)
        assert same.tolist() == [False, True, False, True]
        torch.testing.assert_close(after[lane_keys.ROBOT_POSE][0], after[lane_keys.START_POSE][0])

    def test_explicit_start_poses_and_validation(self):
        env = LaneFollowingEnv(num_envs=3, obs="state", seed=0)
        poses = env.sample_start_poses(3, torch.Generator().manual_seed(7))
        td = reset_at(env, poses)
        torch.testing.assert_close(td[lane_keys.ROBOT_POSE], poses)
        again = env.sample_start_poses(3, torch.Generator().manual_seed(7))
        assert torch.equal(poses, again)
        assert env.map.valid_pose(poses[:, :2], poses[:, 2], factor=1.3).all()
        bad = poses.clone()
        bad[1, :2] = torch.tensor([0.1, 0.1])  # a floor tile
        with pytest.raises(ValueError, match=r"start_pose.*\[1\]"):
            reset_at(env, bad)


class TestCamera:
    def test_shape_dtype_and_sky(self):
        env = LaneFollowingEnv(num_envs=2, camera_size=(30, 40), seed=0)
        pixels = env.reset()["pixels"]
        assert pixels.shape == (2, 30, 40, 3) and pixels.dtype == torch.uint8  # TorchRL's layout
        sky = torch.tensor([0.62, 0.72, 0.85]) * 255
        assert (pixels[0, 0, 0].float() - sky).abs().max() <= 1  # top row: sky
        assert (pixels[0, -1].float().mean(0) - sky).abs().max() > 20  # bottom: ground

    def test_image_changes_with_pose_and_shows_lane_lines(self):
        env = LaneFollowingEnv(num_envs=2, seed=0)
        poses = torch.cat([route_pose(env, 1.0), route_pose(env, 1.0, 0.05, 0.3)])
        pixels = reset_at(env, poses)["pixels"].float()
        assert (pixels[0] - pixels[1]).abs().mean() > 5
        r, g, b = pixels[0].movedim(-1, 0)
        assert ((r > 200) & (g > 150) & (b < 80)).any()  # yellow centre line in view
        assert ((r > 200) & (g > 200) & (b > 200)).any()  # white edge line in view

    def test_domain_randomisation_varies_colours(self):
        env = LaneFollowingEnv(num_envs=2, seed=0, domain_rand=True)
        pose = route_pose(env, 1.0).expand(2, 3)
        pixels = reset_at(env, pose)["pixels"].float()
        assert (pixels[0] - pixels[1]).abs().mean() > 1

    def test_each_robot_sees_what_it_would_alone(self):
        env = LaneFollowingEnv(num_envs=3, seed=0)
        poses = torch.cat([route_pose(env, 0.5), route_pose(env, 2.0, 0.03), route_pose(env, 4.0)])
        together = reset_at(env, poses)["pixels"]
        alone = LaneFollowingEnv(num_envs=1, seed=0)
        for i in range(3):
            assert torch.equal(reset_at(alone, poses[i : i + 1])["pixels"][0], together[i])

    def test_render_top_down(self):
        env = LaneFollowingEnv(num_envs=3, obs="state", seed=0)
        env.reset()
        frame = env.render()
        assert frame.dtype == torch.uint8 and frame.shape[-1] == 3


class TestCompile:
    def test_fallback_to_eager_warns_once(self):
        def branchy(x):
            return x * 2 if bool(x.sum() > 0) else x  # a data-dependent branch

        fn = CompiledOrEager(branchy, "branchy", fullgraph=True)  # fullgraph: cannot break
        with pytest.warns(RuntimeWarning, match="torch.compile of branchy failed"):
            assert fn(torch.ones(2)).tolist() == [2.0, 2.0]
        assert not fn.is_compiled
        assert fn(-torch.ones(2)).tolist() == [-1.0, -1.0]  # eager from now on, no warning

    @pytest.mark.slow
    @pytest.mark.parametrize("obs", ["state", "camera"])
    def test_compiled_env_follows_the_eager_one(self, obs):
        envs = [
            LaneFollowingEnv(num_envs=8, obs=obs, seed=0, compile_signals=c) for c in (False, True)
        ]
        teacher = PurePursuitTeacher(envs[0].map, always=True, sticky=False)
        tds = [env.reset() for env in envs]
        for _ in range(30):
            for i, env in enumerate(envs):
                td = teacher(tds[i])
                td.set(keys.ACTION, td.get(keys.TEACHER_ACTION))
                _, tds[i] = env.step_and_maybe_reset(td)
        eager, compiled = (td.get(lane_keys.ROBOT_POSE) for td in tds)
        torch.testing.assert_close(compiled, eager, atol=1e-4, rtol=1e-4)
        assert not torch.equal(eager, envs[0].reset().get(lane_keys.ROBOT_POSE))  # it moved
        assert envs[1]._measure.is_compiled


class TestPurePursuitTeacher:
    @pytest.mark.parametrize("name", MAPS)
    def test_drives_laps_safely(self, name):
        env = LaneFollowingEnv(name, num_envs=64, obs="state", seed=0)
        teacher = PurePursuitTeacher(env.map, always=True, sticky=False)
        rollout = env.rollout(512, drive(teacher), break_when_any_done=False)
        assert rollout["next", keys.OUT_OF_BOUNDS].sum() == 0
        assert rollout["next", keys.PENALTY].float().mean() < 0.01
        laps = rollout["next", lane_keys.LANE_PROGRESS][:, -1, 0] / env.map.route_length
        assert laps.min() > 0.95  # one lap in 512 steps
        assert rollout["next", lane_keys.LANE_POSE][..., 0].abs().mean() < 0.02

    def test_recovers_from_offsets(self):
        env = LaneFollowingEnv("udem1", num_envs=3, obs="state", seed=0)
        poses = torch.cat(
            [
                route_pose(env, 1.0, 0.08, 0.4),
                route_pose(env, 5.0, -0.1, -0.4),
                route_pose(env, 8.0, 0.0, 0.6),
            ]
        )
        reset_at(env, poses)
        teacher = PurePursuitTeacher(env.map, always=True, sticky=False)
        rollout = env.rollout(
            120, drive(teacher), auto_reset=False, tensordict=reset_at(env, poses)
        )
        assert rollout["next", keys.OUT_OF_BOUNDS].sum() == 0
        assert rollout["next", lane_keys.LANE_ROUTE][:, -20:, 1].abs().max() < 0.02

    def test_gate(self):
        env = LaneFollowingEnv("udem1", num_envs=3, obs="state", seed=0)
        poses = torch.cat(
            [route_pose(env, 1.0, 0.0), route_pose(env, 1.0, 0.05), route_pose(env, 1.0, 0.01)]
        )
        td = reset_at(env, poses)
        td[keys.TEACHER_IN_CONTROL] = torch.tensor([[False], [False], [True]])
        u = PurePursuitTeacher(env.map).uncertainty_step(td)[keys.TEACHER_UNCERTAINTY]
        assert u.flatten().tolist() == [math.inf, 0.0, 0.0]  # far -> 0; sticky -> 0
        u = PurePursuitTeacher(env.map, sticky=False).uncertainty_step(td)[keys.TEACHER_UNCERTAINTY]
        assert u.flatten().tolist() == [math.inf, 0.0, math.inf]

    def test_missing_state_key(self):
        env = LaneFollowingEnv(num_envs=1, obs="state", seed=0)
        with pytest.raises(KeyError, match="teacher_state_primer"):
            PurePursuitTeacher(env.map).uncertainty_step(env.reset())


class TestIntegration:
    @pytest.mark.parametrize("obs", ["state", "camera"])
    def test_rational_mix_through_collector(self, obs):
        def make_env():
            return TransformedEnv(
                LaneFollowingEnv("udem1", num_envs=8, obs=obs, seed=0), teacher_state_primer()
            )

        env = make_env()
        if obs == "state":
            learner = make_state_learner(7, num_samples=10)
        else:
            learner = make_camera_learner(num_samples=10)
        policy = RationalMixPolicy(PurePursuitTeacher(env.map), learner)
        collector = Collector(
            make_env,
            policy,
            frames_per_batch=8 * 64,
            total_frames=8 * 128,
            auto_register_policy_transforms=False,
        )
        try:
            batches = list(collector)
        finally:
            collector.shutdown()
        for batch in batches:
            assert batch.batch_size == (8, 64)
            for key in [
                keys.MIX_SOURCE,
                keys.TEACHER_QUERIED,
                keys.MIX_P_TEACHER,
                ("next", keys.PENALTY),
                ("next", keys.OUT_OF_BOUNDS),
            ]:
                assert key in batch.keys(True, True)
            queried = batch[keys.TEACHER_QUERIED]
            assert torch.equal(queried, torch.isfinite(batch[keys.TEACHER_UNCERTAINTY]))
            acts = (batch[keys.MIX_SOURCE] == keys.SOURCE_TEACHER).squeeze(-1)
            assert torch.equal(batch["action"][acts], batch[keys.TEACHER_ACTION][acts])


class TestMake:
    def test_kinds(self):
        from torchrl_upms.envs.make import make_env, make_teacher

        assert make_env("lane", "udem1", num_envs=3, obs="state").batch_size == (3,)
        assert isinstance(make_teacher("lane", "udem1"), PurePursuitTeacher)
        with pytest.raises(ValueError, match="'carla'.*lane.*duckietown"):
            make_env("carla", "udem1")
        with pytest.raises(ValueError, match="only has a camera"):
            make_env("duckietown", "udem1", obs="state")

    def test_compile_signals_reaches_the_built_in_env(self):
        from torchrl_upms.envs.make import make_env

        env = make_env("lane", "udem1", num_envs=2, obs="state", compile_signals=True)
        assert env.base_env.compiled and isinstance(env.base_env._measure, CompiledOrEager)
        assert not make_env("lane", "udem1", obs="state").base_env.compiled
        with pytest.raises(ValueError, match="compile_signals=True.*'duckietown'"):
            make_env("duckietown", "udem1", compile_signals=True)
