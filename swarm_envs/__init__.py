"""swarm_envs: a fast simulator of e-puck robot swarms, with PettingZoo, Gymnasium and vector faces.

    >>> import swarm_envs
    >>> env = swarm_envs.parallel_env("aac")                  # PettingZoo ParallelEnv, one agent per robot
    >>> import gymnasium as gym
    >>> env = gym.make("swarm_envs/AAC-v0")                   # the whole swarm as one env
    >>> envs = gym.make_vec("swarm_envs/AAC-v0", num_envs=8)  # 8 arenas in one batched engine
    >>> eng = swarm_envs.Engine(swarm_envs.load_mission("aac"), n_arenas=64)

Importing the package registers the Gymnasium ids ``swarm_envs/{Homing,AAC,SAC,CFA}-v0`` and the
PettingZoo ids ``swarm_envs/{homing,aac,sac,cfa}_v0`` (``pettingzoo.make("parallel", ...)``). It stays
light: the engine (Pymunk, Numba) is imported the first time ``Engine`` or an env is used.
"""

from __future__ import annotations

from typing import Any

from swarm_envs.mission import Mission, load_mission, shipped_missions

__all__ = ["Engine", "Mission", "SwarmVecEnv", "load_mission", "parallel_env", "shipped_missions", "GYM_IDS"]

# Gymnasium id -> shipped mission. Ids carry versions; a behaviour change bumps them.
GYM_IDS = {
    "swarm_envs/Homing-v0": "homing",
    "swarm_envs/AAC-v0": "aac",
    "swarm_envs/SAC-v0": "sac",
    "swarm_envs/CFA-v0": "cfa",
}

_LAZY = {
    "Engine": "swarm_envs.engine",
    "parallel_env": "swarm_envs.pettingzoo_env",
    "SwarmVecEnv": "swarm_envs.vector",
}


def __getattr__(name: str) -> Any:
    # PEP 562: import the heavy modules only when their names are first used.
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'swarm_envs' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def _register() -> None:
    from gymnasium.envs.registration import register, registry

    for env_id, mission in GYM_IDS.items():
        if env_id not in registry:  # importing twice (reloads, tests) must not warn
            register(
                id=env_id,
                entry_point="swarm_envs.gym_env:SwarmEnv",
                vector_entry_point="swarm_envs.gym_env:SwarmVectorEnv",
                kwargs={"mission": mission},
                # no max_episode_steps: the env truncates itself at the mission's duration
            )
    try:  # PettingZoo >= 1.27 has a registry; older ones have none, and that is fine
        from pettingzoo import parallel_registry
        from pettingzoo import register as pz_register
    except ImportError:
        return
    for mission in GYM_IDS.values():
        pz_id = f"swarm_envs/{mission}-v0"  # PettingZoo normalises "aac_v0" to "aac-v0"
        if pz_id not in parallel_registry:
            entry = "swarm_envs.pettingzoo_env:parallel_env"
            pz_register("parallel", pz_id, entry_point=entry, kwargs={"mission": mission})


_register()
