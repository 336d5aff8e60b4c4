"""Draws docs/camera.png (what the learner sees) and docs/topdown.png (the map and robots).

python docs/make_pictures.py
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from torchrl_upms.envs.lane import keys as lane_keys  # noqa: E402
from torchrl_upms.envs.lane.env import LaneFollowingEnv  # noqa: E402

here = Path(__file__).parent
env = LaneFollowingEnv("udem1", num_envs=4, camera_size=(120, 160), seed=0)
s = torch.tensor([1.0, 3.4, 5.6, 8.2])  # metres along the route
point, tangent = env.map.route_point(s)
angle = torch.atan2(-tangent[:, 1], tangent[:, 0])
poses = torch.cat([point, angle.unsqueeze(-1)], -1)
td = env.reset(TensorDict({lane_keys.START_POSE: poses}, [4]))

fig, axes = plt.subplots(1, 4, figsize=(16, 3.2))
for ax, img, at in zip(axes, td["pixels"], s.tolist(), strict=True):
    ax.imshow(img.numpy())
    ax.set_title(f"camera, {at:.1f} m along the route")
    ax.axis("off")
fig.tight_layout()
fig.savefig(here / "camera.png", dpi=80)

plt.figure(figsize=(7, 6))
plt.imshow(env.render(120.0).numpy(), extent=[0, env.map.extent[0], env.map.extent[1], 0])
plt.title("udem1: the route (cyan) and four robots")
plt.xlabel("x (m)")
plt.ylabel("z (m)")
plt.savefig(here / "topdown.png", dpi=80, bbox_inches="tight")
print("wrote", here / "camera.png", here / "topdown.png")
