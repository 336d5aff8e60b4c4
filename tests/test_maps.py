"""Tile maps against the real Duckietown simulator's ground truth (tests/data)."""

import ast
import csv
import math
import subprocess
import sys
from importlib.resources import files
from pathlib import Path

import pytest
import torch

from torchrl_upms.envs.lane.maps import texture
from torchrl_upms.envs.lane.maps.heading import tangent_heading, tangent_right, wrap_angle
from torchrl_upms.envs.lane.maps.route import RouteProjection
from torchrl_upms.envs.lane.maps.tile_map import (
    BUILTIN_MAPS,
    LanePose,
    TileMap,
    load_map,
    parse_map_yaml,
)

DATA = Path(__file__).resolve().parent / "data"
MAPS = ["udem1", "loop_empty"]
MIN_ROWS = 2000  # enough rows for the agreement thresholds below to mean something


def ground_truth(name: str) -> dict[str, torch.Tensor]:
    """The columns of ``tests/data/<name>_lane_geometry.csv`` (empty cells: NaN)."""
    with (DATA / f"{name}_lane_geometry.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= MIN_ROWS
    cols = {}
    for key in rows[0]:
        cols[key] = torch.tensor(
            [float(r[key]) if r[key] != "" else math.nan for r in rows], dtype=torch.float64
        )
    return cols


class TestGroundTruth:
    @pytest.mark.parametrize("name", MAPS)
    def test_drivable_agrees(self, name):
        gt, m = ground_truth(name), load_map(name)
        xz = torch.stack([gt["x"], gt["z"]], -1)
        assert torch.equal(m.drivable(xz), gt["drivable"].bool())

    @pytest.mark.parametrize("name,min_agree", [("loop_empty", 1.0), ("udem1", 0.985)])
    def test_valid_pose_agrees(self, name, min_agree):
        # udem1's signs and trees make a few poses invalid in the simulator (collisions): the
        # built-in maps have no objects, so those few rows are the only disagreements.
        gt, m = ground_truth(name), load_map(name)
        xz = torch.stack([gt["x"], gt["z"]], -1)
        valid = m.valid_pose(xz, gt["angle"])
        truth = gt["valid_pose"].bool()
        assert (valid == truth).double().mean() >= min_agree
        assert not (truth & ~valid).any()  # never stricter than the simulator

    @pytest.mark.parametrize("name", MAPS)
    def test_lane_pose_agrees(self, name):
        gt, m = ground_truth(name), load_map(name)
        xz = torch.stack([gt["x"], gt["z"]], -1)
        lp = m.lane_pose(xz, gt["angle"])
        in_lane = gt["in_lane"].bool()
        assert torch.equal(lp["in_lane"], in_lane)
        for key in ["dist", "dot_dir", "angle_rad"]:
            torch.testing.assert_close(lp[key][in_lane], gt[key][in_lane], atol=1e-6, rtol=0)
        point = torch.stack([gt["cx"], gt["cz"]], -1)[in_lane]
        torch.testing.assert_close(lp["point"][in_lane], point, atol=1e-6, rtol=0)

    @pytest.mark.parametrize("name", MAPS)
    def test_float32_is_close(self, name):
        gt, m = ground_truth(name), load_map(name)
        xz = torch.stack([gt["x"], gt["z"]], -1)
        lp = m.lane_pose(xz.float(), gt["angle"].float())
        in_lane = gt["in_lane"].bool()
        err = (lp["dist"][in_lane].double() - gt["dist"][in_lane]).abs()
        assert (err < 1e-3).double().mean() > 0.995


class TestRoute:
    @pytest.mark.parametrize("name", MAPS)
    def test_closed_and_continuous(self, name):
        route = load_map(name).route
        gaps = (route.points.roll(-1, 0) - route.points).norm(dim=-1)
        assert gaps.max() < 0.02  # no jump, including the closing segment
        turn = wrap_angle(route.curvature * gaps)
        assert turn.sum().abs().item() == pytest.approx(2 * math.pi, abs=1e-3)  # one loop

    @pytest.mark.parametrize("name", MAPS)
    def test_route_is_drivable_and_right_lane(self, name):
        m = load_map(name)
        pts = m.route.points.double()
        angle = tangent_heading(m.route.tangents).double()
        assert m.drivable(pts).all()
        assert m.valid_pose(pts, angle).all()
        lp = m.lane_pose(pts, angle)
        assert lp["dist"].abs().max() < 5e-3  # the route is the lane curve its heading selects

    def test_udem1_outer_loop_length(self):
        m = load_map("udem1")
        assert m.route_length == pytest.approx(10.69, abs=0.01)
        # The outer loop: it never enters the inner column (tiles i = 2..4 of rows 2..4).
        ij = (m.route.points / m.tile_size).floor().long()
        inner = (ij[:, 0] >= 2) & (ij[:, 0] <= 4) & (ij[:, 1] >= 2) & (ij[:, 1] <= 4)
        assert not inner.any()

    @pytest.mark.parametrize("name", MAPS)
    def test_projection_roundtrip(self, name):
        m = load_map(name)
        s = torch.rand(500) * m.route_length
        point, tangent = m.route_point(s)
        off = (torch.rand(500) - 0.5) * 0.1  # within the lane: projections are unique
        proj = m.route_projection(point + off.unsqueeze(-1) * tangent_right(tangent))
        torch.testing.assert_close(proj["offset"], off, atol=5e-3, rtol=0)
        ds = torch.remainder(proj["s"] - s + m.route_length / 2, m.route_length)
        assert (ds - m.route_length / 2).abs().max() < 0.01

    @pytest.mark.parametrize("start", [(0, 0), (9, 1), (2, 2)])
    def test_bad_route_start(self, start):  # off the grid, or on floor / grass
        with pytest.raises(ValueError, match="not a drivable tile"):
            load_map("udem1", route_start=start)


class TestResults:
    """Lane poses and route projections are typed, with the documented by-name access."""

    @pytest.mark.parametrize("name", MAPS)
    def test_lane_pose_fields(self, name):
        m = load_map(name)
        xz = torch.rand(64, 2, dtype=torch.float64) * torch.tensor(m.extent, dtype=torch.float64)
        lp = m.lane_pose(xz, torch.rand(64, dtype=torch.float64) * 6)
        assert isinstance(lp, LanePose)
        for key in ["in_lane", "dist", "dot_dir", "angle_rad", "point", "tangent"]:
            assert lp[key] is getattr(lp, key)
            assert len(lp[key]) == 64
        assert lp.dist.dtype == torch.float64 and lp.in_lane.dtype == torch.bool
        with pytest.raises(KeyError):
            lp["s"]

    @pytest.mark.parametrize("name", MAPS)
    def test_route_projection_fields(self, name):
        m = load_map(name)
        proj = m.route_projection(m.route.points[:10])
        assert isinstance(proj, RouteProjection)
        for key in ["index", "s", "offset", "point", "tangent"]:
            assert proj[key] is getattr(proj, key)
        assert torch.equal(proj.index, torch.arange(10))
        with pytest.raises(KeyError):
            proj["dist"]


class TestLoading:
    def test_builtin_maps_are_the_packaged_files(self):
        packaged = files("torchrl_upms.envs.lane.maps") / "maps_data"
        names = {p.name[: -len(".yaml")] for p in packaged.iterdir() if p.name.endswith(".yaml")}
        assert names == set(BUILTIN_MAPS)
        for name in BUILTIN_MAPS:
            m = load_map(name)
            assert m.name == name and m.tile_size == 0.585

    def test_yaml_roundtrip(self, tmp_path):
        yaml = pytest.importorskip("yaml")
        text = (files("torchrl_upms.envs.lane.maps") / "maps_data" / "loop_empty.yaml").read_text()
        tiles, tile_size = parse_map_yaml(text)
        path = tmp_path / "my_loop.yaml"
        path.write_text(yaml.safe_dump({"tiles": tiles, "tile_size": tile_size}))
        m, ref = load_map(path), load_map("loop_empty")
        assert m.name == "my_loop"
        assert m.route_length == pytest.approx(ref.route_length)
        assert torch.equal(m.route.points, ref.route.points)

    @pytest.mark.parametrize(
        "bad,match",
        [
            ("udem2", "Unknown map 'udem2'.*loop_empty.*udem1"),
            ("/nowhere/x.yaml", "Unknown map"),
        ],
    )
    def test_unknown_map(self, bad, match):
        with pytest.raises(ValueError, match=match):
            load_map(bad)

    def test_file_without_tiles(self, tmp_path):
        path = tmp_path / "nothing.yaml"
        path.write_text("tile_size: 0.585\n")
        with pytest.raises(ValueError, match="no 'tiles' grid"):
            load_map(path)

    @pytest.mark.parametrize(
        "tiles,match",
        [
            ([["straight/Q"]], "orientation 'Q'"),
            ([["road/N"]], "kind 'road'"),
            ([["floor"]], "no drivable"),
            ([["straight/N", "floor"]], "leaves the road"),
            ([["straight/N"], []], "same length"),
        ],
    )
    def test_bad_tiles(self, tiles, match):
        with pytest.raises(ValueError, match=match):
            TileMap(tiles)

    def test_texture(self):
        m = load_map("udem1")
        tex = m.texture(50.0)
        assert tex.shape == (3, round(m.extent[1] * 50), round(m.extent[0] * 50))
        assert 0 <= tex.min() and tex.max() <= 1
        # Yellow (centre line) and white (edge) pixels both exist.
        r, g, b = tex
        assert ((r > 0.9) & (g > 0.7) & (b < 0.2)).any()
        assert ((r > 0.9) & (g > 0.9) & (b > 0.9)).any()

    @pytest.mark.e2e
    def test_texture_does_not_import_maps(self):
        # The texture draws tiles only (no import circle with maps): it imports tiles alone.
        source = Path(texture.__file__).read_text()
        imported = {
            node.module
            for node in ast.walk(ast.parse(source))
            if isinstance(node, ast.ImportFrom) and node.module
        }
        assert "torchrl_upms.envs.lane.maps.tile_map" not in imported
        assert "torchrl_upms.envs.lane.maps.tiles" in imported
        code = "import torchrl_upms.envs.lane.maps.texture"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
