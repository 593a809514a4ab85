"""Train your own Stable-Baselines3 agent on the swarm: one PPO policy shared by every robot.

The adapter ``designers.ppo.make_sb3_env`` turns B arenas x N robots into one SB3 ``VecEnv`` of
B * N robots (time limits are truncations: SB3 bootstraps through them). The reward here is
Homing's F with potential-based shaping (robots on the home disc now minus a step ago), so its sum
over a run is F. The saved .zip is a controller: ``PPOPolicySpec(path)`` runs it in the evaluator,
``swarm-demo run`` and ``swarm-demo render``. Run:

    python examples/train_sb3_ppo.py                 # 40,000 robot-steps, 20 s Homing runs
    python examples/train_sb3_ppo.py 4000000 out.zip

A few thousand steps show the workflow, not a good controller: Homing needs millions of robot-steps
(the robots cannot sense their heading; they must learn to find the disc from proximity alone).

The same, with checkpoints, resume and the mission's full duration, as a designer:

    swarm-demo design homing --designer ppo --budget 200 --seed 1 --out runs/homing-ppo
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

from designers.base import save_controller
from designers.evaluator import Evaluator
from designers.ppo import PPOPolicySpec, make_sb3_env
from swarm_envs.mission import load_mission

steps = int(sys.argv[1]) if len(sys.argv) > 1 else 40_000
out = Path(sys.argv[2] if len(sys.argv) > 2 else "homing_ppo.zip").resolve()
torch.set_num_threads(1)

# 8 arenas x 20 robots = 160 robots per env step; 20 s runs (the mission file says 180 s).
# Each robot is rewarded for its own arrival on the home disc (credit="robot", the default).
env = make_sb3_env("homing", n_arenas=8, duration=20, seed=0)
# gSDE: exploration noise held for 16 steps, so that robots drive arcs instead of jittering in place.
model = PPO(
    "MlpPolicy", env, n_steps=50, batch_size=2000, n_epochs=5, use_sde=True, sde_sample_freq=16, seed=0, device="cpu"
)

mission = load_mission("homing", duration=20)
seeds = list(range(100, 110))
with Evaluator(mission, workers=1) as ev:
    model.save(out)
    before = ev.run([PPOPolicySpec(str(out))] * len(seeds), seeds).mission_scores
    model.learn(total_timesteps=steps, progress_bar=False)  # SB3 timesteps are robot-steps here
    model.save(out)
    after = ev.run([PPOPolicySpec(str(out))] * len(seeds), seeds).mission_scores

print(f"trained {model.num_timesteps} robot-steps; episodes seen: {len(model.ep_info_buffer)} arena-runs")
print(f"Homing F (robots home after 20 s) over seeds {seeds[0]}-{seeds[-1]}: "
      f"untrained {np.mean(before):.2f}, trained {np.mean(after):.2f}")  # fmt: skip
save_controller(PPOPolicySpec(str(out)), out.with_suffix(".json"))
print(f"model: {out}  (stable_baselines3.PPO.load)  controller: {out.with_suffix('.json')}")
