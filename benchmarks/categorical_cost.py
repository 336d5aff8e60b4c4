"""The categorical learner's uncertainty cost: MC dropout's 25 samples against one pass, beside
the continuous head of the same network, measured side by side in one run.

For each network (the CNN learner with dropout in its head, the MLP state learner) and head
(continuous: 2 actions and their variance; categorical: 4 logits and their mutual information,
the probabilities' mean and variance), the time of one deterministic pass (eval mode) and of
the 25-sample MC forward (training mode, one batched forward), at 64 rows, and their ratio.
Candidates are interleaved round by round and medians reported.

    python benchmarks/categorical_cost.py            # 11 rounds
    python benchmarks/categorical_cost.py --rounds 5
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch
from tensordict import TensorDict
from torchrl.data import OneHot

from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.modules.models import make_camera_learner, make_state_learner

BATCH = 64
SPEC = OneHot(4, dtype=torch.int64)


def timed(fn, repeats: int) -> float:
    """Milliseconds per call of ``fn``, over ``repeats`` calls."""
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) * 1000 / repeats


def candidates() -> dict[str, tuple]:
    """name: (learner, its input, repeats)."""
    pixels = torch.randint(0, 255, (BATCH, 60, 80, 3), dtype=torch.uint8)
    state = torch.randn(BATCH, 8)
    camera = TensorDict({"pixels": pixels}, [BATCH])
    vector = TensorDict({"observation": state}, [BATCH])
    return {
        "CNN head-only, continuous (2)": (make_camera_learner(action_dim=2), camera, 5),
        "CNN head-only, categorical (4)": (make_camera_learner(action_spec=SPEC), camera, 5),
        "MLP, continuous (2)": (make_state_learner(8, action_dim=2), vector, 200),
        "MLP, categorical (4)": (make_state_learner(8, action_spec=SPEC), vector, 200),
    }


@torch.no_grad()
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=11)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    keep_freed_memory()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    parts = candidates()
    times: dict[tuple[str, str], list[float]] = {}
    for _ in range(args.rounds):
        for name, (learner, td, repeats) in parts.items():
            for mode in ("one pass", "25 samples"):
                learner.train(mode == "25 samples")
                ms = timed(lambda learner=learner, td=td: learner(td.clone()), repeats)
                times.setdefault((name, mode), []).append(ms)
    print(
        f"{BATCH} rows, {args.rounds} rounds, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, {platform.processor() or platform.machine()}\n"
    )
    print("| learner | one pass (ms) | 25 MC samples, batched (ms) | samples / one pass |")
    print("|---|---|---|---|")
    for name in parts:
        one = statistics.median(times[(name, "one pass")])
        many = statistics.median(times[(name, "25 samples")])
        print(f"| {name} | {one:.3f} | {many:.3f} | {many / one:.2f}x |")


if __name__ == "__main__":
    main()
