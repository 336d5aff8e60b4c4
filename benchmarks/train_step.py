"""One training step of the camera learner (minibatch of 32, AdaGrad): what each lever buys.

Each variant runs in a fresh process (the allocator setting is process-wide), the variants
interleaved round by round; the median of the rounds is printed, each round the median of
100 steps after 20 of warm-up. Variants: plain eager; with
:func:`~torchrl_upms._utils.allocator.keep_freed_memory`; then, with it, one torch thread (what each
of ``table1.py --jobs 2`` gets), bf16 autocast, and ``torch.compile`` of the whole step. Only
the allocator keeps the numbers bit for bit; the others are measured to say what they would
buy.

    python benchmarks/train_step.py
    python benchmarks/train_step.py --rounds 5
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--rounds", type=int, default=3)
parser.add_argument("--variant", default=None, help=argparse.SUPPRESS)
args = parser.parse_args()

VARIANTS = {
    "eager, 2 threads": [],
    "keep_freed_memory, 2 threads": ["allocator"],
    "keep_freed_memory, 1 thread": ["allocator", "one-thread"],
    "keep_freed_memory, bf16 autocast": ["allocator", "bf16"],
    "keep_freed_memory, torch.compile": ["allocator", "compile"],
}

if args.variant is not None:  # one measurement, in its own process
    flags = VARIANTS[args.variant]
    if "allocator" in flags:
        from torchrl_upms._utils.allocator import keep_freed_memory

        keep_freed_memory()
    import torch

    from torchrl_upms.modules.models import make_camera_learner

    if "one-thread" in flags:
        torch.set_num_threads(1)
    torch.manual_seed(0)
    learner = make_camera_learner()
    optimizer = torch.optim.Adagrad(learner.parameters(), lr=1e-3)
    pixels = torch.randint(0, 255, (32, 60, 80, 3), dtype=torch.uint8)
    label = torch.randn(32, 2)

    def step() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled="bf16" in flags):
            prediction = learner.predict(pixels)
        loss = (prediction.float() - label).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    started = time.perf_counter()
    if "compile" in flags:
        step = torch.compile(step)
    for _ in range(20):
        step()
    warm = time.perf_counter() - started
    times = []
    for _ in range(100):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    print(statistics.median(times) * 1e3, warm)
    sys.exit(0)

results: dict[str, list[float]] = {name: [] for name in VARIANTS}
warmups: dict[str, float] = {}
for _ in range(args.rounds):
    for name in VARIANTS:
        out = subprocess.run(
            [sys.executable, __file__, "--variant", name],
            capture_output=True,
            text=True,
            check=True,
        )
        ms, warm = map(float, out.stdout.split()[-2:])
        results[name].append(ms)
        warmups[name] = warm

base = statistics.median(results["eager, 2 threads"])
print("| variant | ms per step | vs eager | first 20 steps (s, with compilation) |")
print("|---|---|---|---|")
for name, values in results.items():
    ms = statistics.median(values)
    print(f"| {name} | {ms:.2f} | {base / ms:.2f}x | {warmups[name]:.1f} |")
