"""The paper's feature map on positions that come from elsewhere: no engine, no designer.

`irl.landmark_features(mission)` builds phi from a mission's geometry alone. It maps final
positions (N, 2) -> features (k,), or a batch (B, N, 2) -> (B, k), k = N x (patches + 1): per
landmark (floor patch) and per robot 10^(-2 x / d), x the distance to the patch (0 when a wall is in
the way), then the nearest-peer block; each block sorted descending. Run:

    python examples/feature_map_positions.py
"""

from __future__ import annotations

import numpy as np

import irl
from swarm_envs import load_mission

mission = load_mission("sac")
phi = irl.landmark_features(mission)

# Positions from anywhere: here a tracking system's log would do; we make two swarms by hand.
rng = np.random.default_rng(0)
in_shelter = np.column_stack([rng.uniform(-0.25, 0.25, 20), rng.uniform(-0.05, 0.05, 20)])
spread_out = np.column_stack([rng.uniform(-0.8, 0.8, 20), rng.uniform(-0.8, 0.8, 20)])

features = phi(np.stack([in_shelter, spread_out]))  # (2, 100)
print(f"{len(phi.names)} features, e.g. {phi.names[:2]} ... {phi.names[-1]}")
for label, f in zip(["in the shelter", "spread out"], features, strict=True):
    blocks = f.reshape(-1, mission.swarm_size)  # one row per landmark, the peer block last
    print(f"{label:>15}: mean per block", np.array2string(blocks.mean(1), precision=3))


# Compose maps: the landmark map next to a map of your own.
class MeanHeight:
    names = ["mean_y"]

    def __call__(self, positions):
        return np.asarray(positions)[..., 1].mean(-1, keepdims=True)


both = irl.concat(phi, MeanHeight())
print("composed map:", both(in_shelter).shape, both.names[-1])
