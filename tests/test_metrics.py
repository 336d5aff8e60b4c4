"""Per-episode tallies, the Table-I summary, the CSV round trip and Fig. 3."""

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_upms import keys
from torchrl_upms.record.fig3 import plot_fig3
from torchrl_upms.record.reports import (
    CSV_COLUMNS,
    read_metrics_csv,
    summarize,
    summary_markdown,
    write_metrics_csv,
)
from torchrl_upms.trainers.tally import EPISODE_METRICS, EpisodeTally


def batch(queried, source, oob=None, penalty=None):
    data = {
        keys.TEACHER_QUERIED: torch.tensor(queried).unsqueeze(-1),
        keys.MIX_SOURCE: torch.tensor(source).unsqueeze(-1),
        ("next", "reward"): torch.ones(len(source), 1),
    }
    if oob is not None:
        data[("next", keys.OUT_OF_BOUNDS)] = torch.tensor(oob).unsqueeze(-1)
    if penalty is not None:
        data[("next", keys.PENALTY)] = torch.tensor(penalty).unsqueeze(-1)
    return TensorDict(data, [len(source)])


def rows(alg, seed, per_episode, robots=1):
    return [
        {
            "algorithm": alg,
            "seed": seed,
            "episode": e,
            "num_envs": robots,
            "interventions": i,
            "safety_violations": v,
            "penalties": p,
            "eval_out_of_bounds": 1.0 if e == len(per_episode) - 1 else None,
        }
        for e, (i, v, p) in enumerate(per_episode)
    ]


class TestTally:
    def test_counts(self):
        tally = EpisodeTally()
        tally.add(batch([True, False, True], [0, 1, 2], [False, True, False], [True, True, False]))
        tally.add(batch([False], [1], [True], [False]))
        out = tally.result()
        assert (out["interventions"], out["safety_violations"], out["penalties"]) == (2, 2, 2)
        assert (out["teacher_steps"], out["learner_steps"], out["explorer_steps"]) == (1, 2, 1)
        assert out["frames"] == 4 and out["reward"] == 4.0

    def test_missing_keys_are_unavailable_not_zero(self):
        tally = EpisodeTally()
        tally.add(batch([True], [0], oob=[False]))
        out = tally.result()
        assert out["penalties"] is None and out["safety_violations"] == 0


class TestSummary:
    def test_mean_and_std_across_seeds(self):
        data = rows("upms", 0, [(10, 0, 2), (4, 1, 0)]) + rows("upms", 1, [(6, 0, 1), (2, 1, 1)])
        out = summarize(data)["upms"]
        assert out["interventions"] == pytest.approx((11.0, math.sqrt(18)))  # 14 and 8
        assert out["safety_violations"] == pytest.approx((1.0, 0.0))
        assert out["penalties"] == pytest.approx((1.0, 0.0))  # per episode: 1 and 1
        assert out["eval_out_of_bounds"] == pytest.approx((1.0, 0.0))
        assert out["eval_laps"] is None

    def test_per_robot(self):
        out = summarize(rows("dagger", 0, [(40, 4, 8)], robots=4))["dagger"]
        assert out["interventions"][0] == 10 and out["penalties"][0] == 2

    def test_markdown(self):
        text = summary_markdown(summarize(rows("upms", 0, [(10, 0, 2)])), seeds=1)
        assert "| upms |" in text and "10.00 +- 0.00" in text and "n/a" in text


class TestCsv:
    def test_every_tallied_metric_but_frames_is_a_column(self):
        assert set(EPISODE_METRICS) - set(CSV_COLUMNS) == {"frames"}


class TestFig3:
    def test_no_backend_switch(self, tmp_path):
        # A notebook user's backend stays what it was: the figure draws on its own canvas.
        import matplotlib

        before = matplotlib.get_backend()
        matplotlib.use("svg")  # any non-Agg backend stands for the user's
        try:
            plot_fig3(rows("upms", 0, [(1, 0, 0)]), tmp_path / "fig3.png")
            assert matplotlib.get_backend() == "svg"
        finally:
            matplotlib.use(before)


def test_csv_roundtrip_and_fig3(tmp_path):
    data = rows("upms", 0, [(10, 0, 2), (4, 1, 0)]) + rows("dagger", 0, [(9, 0, 1), (8, 0, 0)])
    path = write_metrics_csv(data, tmp_path / "metrics.csv")
    back = read_metrics_csv(path)
    assert len(back) == 4 and back[0]["algorithm"] == "upms"
    assert summarize(back)["upms"]["interventions"][0] == 14
    png = plot_fig3(back, tmp_path / "fig3.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
