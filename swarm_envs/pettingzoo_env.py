# noqa: D212, D415
"""
# e-puck swarm missions (PettingZoo Parallel API)

| Creation             | `swarm_envs.parallel_env("aac")` or `pettingzoo.make("parallel", "swarm_envs/aac_v0")` |
|----------------------|-------------------------------------------------------------------------------|
| Missions             | `homing`, `aac`, `sac`, `cfa` (shipped), or any mission file                   |
| Parallel API         | Yes (no AEC form: every robot acts at every step)                              |
| Agents               | `agents = ['epuck_0', 'epuck_1', ..., 'epuck_19']`                             |
| Agents               | 20 (the mission's `swarm_size`)                                                 |
| Action Shape         | (2,)                                                                           |
| Action Values        | [-1, 1]                                                                        |
| Observation Shape    | (22,)                                                                          |
| Observation Values   | see the table below                                                            |

A swarm of e-puck robots (reference model RM1.1) in a dodecagonal arena of about 4.9 m^2, simulated
by the batched engine (`swarm_envs.engine.Engine`) with one arena. One agent per robot; all robots
act together, and one `step` advances the physics by one control step (0.1 s). The robots are
interchangeable and cooperate: they share one reward, the mission's.

**Observations** (float32, the reference-model readings every controller of the project reads):

| index  | meaning                                                         | values          |
|--------|-----------------------------------------------------------------|-----------------|
| 0-7    | proximity at 17, 50, 90, 150, 210, 270, 310, 343 degrees         | [0, 1]          |
| 8-15   | light at the same angles (0 when the light is off or occluded)   | [0, 1]          |
| 16-18  | ground class over the last 5 steps: black 0, grey 0.5, white 1   | {0, 0.5, 1}     |
| 19     | n, robots heard this step (range-and-bearing, 0.7 m, 85 % loss) | [0, N - 1]      |
| 20-21  | attraction vector (x ahead, y left), messages of the last 10 steps | [-10 (N-1), 10 (N-1)] |

Every reading carries the sensors' noise. The attraction bound is loose but exact: at most N - 1
messages per step, 10 steps kept, each of length 1 / (1 + range in cm) <= 1.

**Actions**: (left, right) wheel velocity as fractions of 0.12 m/s, in [-1, 1]. Values outside are
clipped; an action of the wrong shape, containing NaN, for an unknown agent, or missing for a live
agent raises `swarm_envs.errors.ActionError` naming the agent.

**Rewards**: every robot gets the swarm's reward, the increment of the mission's objective F:

- cumulative objectives (AAC, SAC: F sums over steps the robots on the target area): the reward of
  a step is the number of robots on the target area after it;
- final-state objectives (Homing: robots on the home disc at the end; CFA: 250 - E[d] in cm): the
  reward is 0 on every step but the last, and F of the final state on the last.

So the rewards of a run sum to F exactly. `infos[agent]["F"]` is that sum so far (the mission's F
so far for AAC and SAC; 0, then F at the last step, for Homing and CFA).

**Episode end**: *truncation* only. After the mission's duration (default 180 s = 1800 steps) every
agent's truncation is True on the same step and `agents` becomes `[]`; terminations are always False
(a time limit is not a terminal state: bootstrap through it). `step` after that raises
`swarm_envs.errors.EpisodeOverError`; call `reset`.

**Seeding**: `reset(seed=s)` seeds the env's generator (`np_random`, Gymnasium's pattern) and draws
the engine seed of the run from it, so the same seed gives the same run, and later `reset()` calls
without a seed give new, reproducible runs. `seed=None` the first time draws fresh entropy. The
same `s` gives the same run as `gymnasium.make("swarm_envs/AAC-v0").reset(seed=s)`.

### Arguments

```python
swarm_envs.parallel_env(mission="aac", render_mode=None, duration=180.0, swarm_size=20)
```

`mission`: a shipped mission's name (`swarm_envs.shipped_missions()`), the path of a mission `.toml`
file (format: `swarm_envs/missions/README.md`), or a `Mission`.

`render_mode`: `None`, `"rgb_array"` (`render()` returns a (480, 480, 3) uint8 frame) or `"human"`
(a matplotlib window, updated after every reset and step).

`**overrides`: mission fields to replace, forwarded to `load_mission`: `duration` (seconds),
`swarm_size`, `name`, `description`. Any other keyword is an error.

### Version History

* v0: initial
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from swarm_envs.engine import Engine
from swarm_envs.errors import ActionError, EpisodeOverError
from swarm_envs.render import RENDER_FPS, HumanViewer, face_render
from swarm_envs.vector import (
    MissionLike,
    MissionReward,
    engine_seed,
    resolve_mission,
    robot_action_space,
    robot_observation_space,
)

AgentID = str
VERSION = 0


def env_name(mission_name: str) -> str:
    """The versioned name of a mission's env, e.g. ``swarm_envs/aac_v0``."""
    return f"swarm_envs/{mission_name}_v{VERSION}"


class SwarmParallelEnv(ParallelEnv):
    """One arena of the engine, one agent per robot (see the module's docs)."""

    metadata = {
        "name": env_name("aac"),
        "render_modes": ["human", "rgb_array"],
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(self, mission: MissionLike = "aac", render_mode: str | None = None, **overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = self.metadata["render_modes"]
            raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}.")
        self.mission = resolve_mission(mission, **overrides)
        self.metadata = {**type(self).metadata, "name": env_name(self.mission.name)}
        self.render_mode = render_mode
        self.engine = Engine(self.mission, n_arenas=1)
        n = self.engine.n_robots
        self.possible_agents: list[AgentID] = [f"epuck_{i}" for i in range(n)]
        self.agents: list[AgentID] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        # One space object per env, shared by all agents (identical robots): cached, as the API asks.
        self._observation_space = robot_observation_space(n)
        self._action_spaces = {a: robot_action_space() for a in self.possible_agents}
        self._reward = MissionReward()
        self._np_random: np.random.Generator | None = None
        self._viewer = HumanViewer(self.metadata["name"])  # opens a window on first show

    # --- spaces --------------------------------------------------------------------------------
    def observation_space(self, agent: AgentID) -> spaces.Box:
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: AgentID) -> spaces.Box:
        self._check_agent(agent)
        return self._action_spaces[agent]  # one per agent, so that seeding one leaves the others

    @property
    def np_random(self) -> np.random.Generator:
        """The env's own generator (Gymnasium's pattern); seeded from entropy if never seeded."""
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    # --- the loop ------------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[AgentID, np.ndarray], dict[AgentID, dict[str, Any]]]:
        """Start a new run; ``seed`` seeds the env's generator (None: go on with it). ``options`` unused."""
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        obs = self.engine.reset([engine_seed(self.np_random)])[0].copy()
        self._reward.reset(self.engine)
        self.agents = list(self.possible_agents)
        if self.render_mode == "human":
            self.render()
        return self._per_agent(obs), {a: {"F": 0.0} for a in self.agents}

    def step(self, actions: dict[AgentID, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Advance every robot one control step; ``actions`` maps each live agent to (left, right)."""
        if not self.agents:
            if self.engine.space is None:
                raise EpisodeOverError("Call reset() before step().")
            raise EpisodeOverError(
                f"The episode ended after {self.mission.steps} steps (the mission's duration, "
                f"{self.mission.duration} s) and every agent was truncated; call reset() to start a new one."
            )
        joint = self._joint_action(actions)
        obs = self.engine.step(joint[None])[0].copy()
        reward = float(self._reward(self.engine)[0])
        F = float(self._reward.F[0])
        done = self.engine.done
        agents = self.agents
        observations = self._per_agent(obs)
        rewards = {a: reward for a in agents}
        terminations = {a: False for a in agents}
        truncations = {a: done for a in agents}
        infos = {a: {"F": F} for a in agents}
        if done:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        """The arena as a (480, 480, 3) uint8 frame ("rgb_array"), or drawn in a window ("human")."""
        return face_render(self.render_mode, self.engine, self._viewer, "to swarm_envs.parallel_env(...)")

    def close(self) -> None:
        self._viewer.close()

    # --- helpers -------------------------------------------------------------------------------
    def _per_agent(self, obs: np.ndarray) -> dict[AgentID, np.ndarray]:
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}

    def _check_agent(self, agent: AgentID) -> None:
        if agent not in self._index:
            raise KeyError(
                f"Unknown agent {agent!r}; this env's agents are epuck_0 .. epuck_{len(self.possible_agents) - 1}."
            )

    def _joint_action(self, actions: dict[AgentID, Any]) -> np.ndarray:
        """The (N, 2) wheel commands from the agents' actions, checked and clipped to [-1, 1]."""
        if not isinstance(actions, dict):
            raise ActionError(f"actions must be a dict {{agent: (left, right)}}, got {type(actions).__name__}.")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ActionError(
                f"actions name unknown agent {unknown[0]!r}; the live agents are {self.agents[0]} .. {self.agents[-1]}."
            )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ActionError(
                f"actions are missing for agent {missing[0]!r} ({len(missing)} missing in all); every live "
                "agent must act at every step."
            )
        joint = np.empty((len(self.possible_agents), 2))
        for agent, action in actions.items():
            try:
                a = np.asarray(action, dtype=float)
            except (TypeError, ValueError):
                raise ActionError(f"action of agent {agent!r} must be 2 numbers in [-1, 1], got {action!r}.") from None
            if a.shape != (2,):
                raise ActionError(
                    f"action of agent {agent!r} must have shape (2,) (left, right wheel in [-1, 1]), "
                    f"got shape {a.shape}."
                )
            if np.isnan(a).any():
                raise ActionError(f"action of agent {agent!r} contains NaN: {a.tolist()}; use numbers in [-1, 1].")
            joint[self._index[agent]] = a
        return np.clip(joint, -1.0, 1.0)


def parallel_env(mission: MissionLike = "aac", render_mode: str | None = None, **overrides: Any) -> SwarmParallelEnv:
    """A PettingZoo ParallelEnv of ``mission`` (see this module's docs for the arguments)."""
    return SwarmParallelEnv(mission, render_mode=render_mode, **overrides)
