"""
# e-puck swarm missions (Gymnasium API): the whole swarm as one env

| Ids               | `swarm_envs/Homing-v0`, `swarm_envs/AAC-v0`, `swarm_envs/SAC-v0`, `swarm_envs/CFA-v0` |
|-------------------|-----------------------------------------------------------------------------|
| Creation          | `gymnasium.make("swarm_envs/AAC-v0")` (after `import swarm_envs`), or          |
|                   | `gymnasium.make("swarm_envs:swarm_envs/AAC-v0")` without the import          |
| Vector creation   | `gymnasium.make_vec("swarm_envs/AAC-v0", num_envs=8)`: a native VectorEnv,     |
|                   | all arenas in one batched engine (not copies of the env)                     |
| Action Space      | `Box(-1, 1, (N, 2), float32)`, N = swarm size (20)                            |
| Observation Space | `Box(low, high, (N, 22), float32)`                                            |

A swarm of N e-puck robots (reference model RM1.1) in a dodecagonal arena, simulated by the batched
engine (`swarm_envs.engine.Engine`) with one arena; one `step` is one control step (0.1 s) of every
robot. The agent is the swarm: one policy sees every robot's readings and drives every robot. (For
one agent per robot use the PettingZoo face, `swarm_envs.parallel_env`; for a shared policy over
many arenas, `swarm_envs.vector.SwarmVecEnv`.)

## Action Space

`(N, 2)` float32: row i is robot i's (left, right) wheel velocity as a fraction of 0.12 m/s, in
[-1, 1]. Values outside are clipped. A wrong shape or NaN raises `swarm_envs.errors.ActionError`.

## Observation Space

`(N, 22)` float32: row i is robot i's reference-model readings.

| column | observation                                                     | min          | max         |
|--------|-----------------------------------------------------------------|--------------|-------------|
| 0-7    | proximity at 17, 50, 90, 150, 210, 270, 310, 343 degrees         | 0            | 1           |
| 8-15   | light at the same angles                                        | 0            | 1           |
| 16-18  | ground class over 5 steps: black 0, grey 0.5, white 1            | 0            | 1           |
| 19     | n, robots heard this step (range-and-bearing)                   | 0            | N - 1       |
| 20-21  | attraction vector (x ahead, y left), last 10 steps of messages   | -10 (N - 1)  | 10 (N - 1)  |

## Rewards

The increment of the mission's objective F. AAC and SAC (F sums over steps the robots on the target
area): the reward of a step is the number of robots on the target area after it. Homing and CFA
(F read from the final state): 0 on every step but the last, which gets F. A run's rewards sum to F.
`info["F"]` is that sum so far.

## Starting State

Robots uniform over the mission's start region, headings uniform, never overlapping (SPEC §2).

## Episode End

*Truncation* at the mission's duration (default 180 s = 1800 steps): `truncated` is True, and
`terminated` is always False (a time limit, not a terminal state). `step` after it raises
`swarm_envs.errors.EpisodeOverError`. No `TimeLimit` wrapper is needed: the env truncates itself.

## Vector env (`make_vec`)

`SwarmVectorEnv`: observations `(num_envs, N, 22)`, actions `(num_envs, N, 2)`, rewards, terminated,
truncated `(num_envs,)`; `metadata["autoreset_mode"]` is `AutoresetMode.NEXT_STEP`: all arenas truncate
on the same step (they share the duration); the next `step` ignores its actions, starts new runs and
returns their first observations with reward 0 and terminated = truncated = False.
`reset(seed=s)` spawns the arenas' generators from `SeedSequence(s)`; `reset(seed=[s0, s1, ...])`
makes arena b replay `gymnasium.make(id).reset(seed=sb)`. `infos["F"]` (with mask `"_F"`) is each
arena's return so far. `render()` in `"rgb_array"` mode returns one frame per arena.

## Arguments

```python
gymnasium.make("swarm_envs/AAC-v0", render_mode=None, mission_file=None, duration=180.0, swarm_size=20)
```

`mission_file`: the path of a mission `.toml` file (format: `swarm_envs/missions/README.md`); it
replaces the id's mission. `mission=` (a name, a path or a `Mission`) does the same.

`render_mode`: `None`, `"rgb_array"` (`render()` returns a (480, 480, 3) uint8 frame) or `"human"`
(a matplotlib window, updated after every reset and step).

`**overrides`: mission fields to replace, forwarded to `load_mission`: `duration` (seconds),
`swarm_size`, `name`, `description`. Any other keyword is an error.

## Seeding

`reset(seed=s)` seeds the env's `np_random` and draws the run's engine seed from it: the same seed
gives the same run; later `reset()` calls go on with the generator.

## Version History

* v0: initial
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import logger, spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from swarm_envs.engine import Engine
from swarm_envs.errors import EpisodeOverError
from swarm_envs.render import RENDER_FPS, HumanViewer, face_render, render_frame
from swarm_envs.vector import (
    ArenaSeeds,
    MissionLike,
    MissionReward,
    Seed,
    check_actions,
    engine_seed,
    observation_bounds,
    resolve_mission,
)

RENDER_MODES = ["human", "rgb_array"]


def swarm_spaces(n_robots: int) -> tuple[spaces.Box, spaces.Box]:
    """The whole swarm's observation (N, 22) and action (N, 2) spaces."""
    low, high = observation_bounds(n_robots)
    obs = spaces.Box(np.tile(low, (n_robots, 1)), np.tile(high, (n_robots, 1)), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(n_robots, 2), dtype=np.float32)
    return obs, act


def _check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}.")


class SwarmEnv(gym.Env):
    """The whole swarm of one arena as one Gymnasium env (see the module's docs)."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": RENDER_FPS}

    def __init__(
        self,
        mission: MissionLike = "aac",
        mission_file: str | Path | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ):
        _check_render_mode(render_mode)
        self.mission = resolve_mission(mission, mission_file, **overrides)
        self.render_mode = render_mode
        self.engine = Engine(self.mission, n_arenas=1)
        self.observation_space, self.action_space = swarm_spaces(self.engine.n_robots)
        self._reward = MissionReward()
        self._viewer = HumanViewer(f"swarm_envs {self.mission.name}")  # opens a window on first show

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        obs = self.engine.reset([engine_seed(self.np_random)])[0].copy()
        self._reward.reset(self.engine)
        if self.render_mode == "human":
            self.render()
        return obs, {"F": 0.0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.engine.space is None:
            raise EpisodeOverError("Call reset() before step().")
        if self.engine.done:
            raise EpisodeOverError(
                f"The episode was truncated after {self.mission.steps} steps (the mission's duration, "
                f"{self.mission.duration} s); call reset() to start a new one."
            )
        a = check_actions(action, self.action_space.shape, "action")
        obs = self.engine.step(a[None])[0].copy()
        reward = float(self._reward(self.engine)[0])
        if self.render_mode == "human":
            self.render()
        return obs, reward, False, self.engine.done, {"F": float(self._reward.F[0])}

    def render(self) -> np.ndarray | None:
        how_to = 'to gymnasium.make, e.g. gymnasium.make("swarm_envs/AAC-v0", render_mode="rgb_array")'
        return face_render(self.render_mode, self.engine, self._viewer, how_to)

    def close(self) -> None:
        self._viewer.close()


class SwarmVectorEnv(VectorEnv):
    """``num_envs`` arenas in ONE batched engine, each the swarm env above (see the module's docs)."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": RENDER_FPS, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        mission: MissionLike = "aac",
        mission_file: str | Path | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}.")
        _check_render_mode(render_mode)
        self.mission = resolve_mission(mission, mission_file, **overrides)
        self.render_mode = render_mode
        self.num_envs = int(num_envs)
        self.engine = Engine(self.mission, n_arenas=self.num_envs)
        self.single_observation_space, self.single_action_space = swarm_spaces(self.engine.n_robots)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._reward = MissionReward()
        self._seeds = ArenaSeeds(self.num_envs)
        self._autoreset = False  # the previous step ended the runs: this step starts new ones
        self._viewer = HumanViewer(f"swarm_envs {self.mission.name} (arena 0)")

    def reset(self, *, seed: Seed = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None or self._seeds.rngs is None:
            self._seeds.seed(seed)
        obs = self._new_runs()
        return obs, {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        B = self.num_envs
        if self.engine.space is None:
            raise EpisodeOverError("Call reset() before step().")
        if self._autoreset:  # NEXT_STEP autoreset: actions ignored, every arena starts a new run
            obs = self._new_runs()
            return obs, np.zeros(B), np.zeros(B, bool), np.zeros(B, bool), {}
        a = check_actions(actions, self.action_space.shape)
        obs = self.engine.step(a).copy()
        rewards = self._reward(self.engine)
        truncated = np.full(B, self.engine.done)
        self._autoreset = self.engine.done
        if self.render_mode == "human":
            self.render()
        infos = {"F": self._reward.F.copy(), "_F": np.ones(B, bool)}
        return obs, rewards, np.zeros(B, bool), truncated, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        """``"rgb_array"``: one (480, 480, 3) frame per arena; ``"human"``: arena 0 in a window."""
        if self.render_mode is None:
            logger.warn("You are calling render() without a render_mode; pass render_mode='rgb_array' or 'human'.")
            return None
        if self.render_mode == "rgb_array":
            return tuple(render_frame(self.engine, b) for b in range(self.num_envs))
        self._viewer.show(render_frame(self.engine, 0))
        return None

    def close_extras(self, **kwargs: Any) -> None:
        self._viewer.close()

    def _new_runs(self) -> np.ndarray:
        obs = self.engine.reset(self._seeds.next()).copy()
        self._reward.reset(self.engine)
        self._autoreset = False
        if self.render_mode == "human":
            self.render()
        return obs
