"""How often the privileged CarRacing teacher completes a lap, alone, on seeded tracks.

For each seed the teacher drives (always attending) until the lap is finished (CarRacing
terminates when every tile is visited), the car leaves the playfield, or ``--steps`` pass.
Prints one line per seed and the completion rate, the steps to finish, the off-road events
and the largest distance from the centre line. Needs the box2d extra.

    python benchmarks/car_racing_teacher.py --seeds 20
"""

from __future__ import annotations

import argparse
import time

import torch

from torchrl_upms import keys
from torchrl_upms.envs import car_racing  # noqa: E402
from torchrl_upms.envs.car_racing import make_car_racing_env, make_car_racing_teacher
from torchrl_upms.envs.lane import keys as lane_keys  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--seeds", type=int, default=20)
parser.add_argument("--first-seed", type=int, default=0)
parser.add_argument("--steps", type=int, default=1000, help="CarRacing's own time limit")
args = parser.parse_args()

env = make_car_racing_env(max_episode_steps=args.steps)
teacher = make_car_racing_teacher(always=True, sticky=False)
finished, steps_to_finish, events_total, started = 0, [], 0, time.time()
frames = 0
for seed in range(args.first_seed, args.first_seed + args.seeds):
    env.set_seed(seed)
    td = env.reset()
    events, worst, step = 0, 0.0, 0
    with torch.no_grad():
        while step < args.steps:
            step += 1
            td["action"] = teacher(td)[keys.TEACHER_ACTION]
            nxt = env.step(td)["next"]
            events += int(nxt[keys.OUT_OF_BOUNDS].sum())
            worst = max(worst, float(nxt[lane_keys.LANE_POSE][0].abs()))
            if nxt["done"].any():
                break
            td = nxt
    frames += step
    lap = bool(nxt["terminated"]) and float(nxt[car_racing.TRACK_PROGRESS]) > 0.9
    finished += lap
    events_total += events
    if lap:
        steps_to_finish.append(step)
    print(
        f"seed {seed:3d}: {'lap in ' + str(step) + ' steps' if lap else 'no lap':>18}, "
        f"progress {float(nxt[car_racing.TRACK_PROGRESS]):.2f}, off-road {events}, "
        f"max |dist| {worst:.1f}",
        flush=True,
    )
mean_steps = sum(steps_to_finish) / max(1, len(steps_to_finish))
print(
    f"\n{finished}/{args.seeds} laps completed within {args.steps} steps "
    f"(mean {mean_steps:.0f} steps when completed); {events_total} off-road events in all; "
    f"{frames / (time.time() - started):.0f} steps/s"
)
env.close()
