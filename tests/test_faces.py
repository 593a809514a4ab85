"""The API faces over the engine: PettingZoo, Gymnasium (single and vector) and the learner vector face.

The same checks run on every mission (habit 9): PettingZoo's parallel_api_test and parallel_seed_test,
Gymnasium's check_env, an exact determinism rollout, and the reward/truncation invariants.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, VectorEnv
from pettingzoo.test import parallel_api_test, parallel_seed_test

import swarm_envs
from swarm_envs.errors import ActionError, EpisodeOverError, MissionError, UnknownMissionError
from swarm_envs.gym_env import SwarmEnv, SwarmVectorEnv
from swarm_envs.mission import MISSIONS_DIR
from swarm_envs.vector import MissionReward, SwarmVecEnv, mission_return

MISSIONS = ["homing", "aac", "sac", "cfa"]
SHORT = 3.0  # seconds: 30 steps keep every test fast


def random_actions(env, rng: np.random.Generator) -> dict:
    return {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}


def rollout_pz(env, seed: int, steps: int, action_seed: int = 0):
    """Observations and rewards of ``steps`` steps with seeded random actions."""
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    trace_obs, trace_rew = [np.stack(list(obs.values()))], []
    for _ in range(steps):
        obs, rew, *_ = env.step(random_actions(env, rng))
        trace_obs.append(np.stack(list(obs.values())))
        trace_rew.append(list(rew.values()))
    return np.array(trace_obs), np.array(trace_rew)


# --- package --------------------------------------------------------------------------------------


def test_public_api_and_light_import():
    assert set(swarm_envs.shipped_missions()) >= set(MISSIONS)
    assert callable(swarm_envs.parallel_env) and swarm_envs.Engine.__name__ == "Engine"
    code = "import sys, swarm_envs; assert 'pymunk' not in sys.modules and 'numba' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_gymnasium_and_pettingzoo_ids_registered():
    for gid in ["swarm_envs/Homing-v0", "swarm_envs/AAC-v0", "swarm_envs/SAC-v0", "swarm_envs/CFA-v0"]:
        spec = gym.spec(gid)
        assert spec.entry_point and spec.vector_entry_point
    env = pettingzoo.make("parallel", "swarm_envs/sac_v0", duration=SHORT)
    assert env.metadata["name"] == "swarm_envs/sac_v0" and len(env.possible_agents) == 20


# --- PettingZoo -----------------------------------------------------------------------------------


@pytest.mark.parametrize("mission", MISSIONS)
def test_parallel_api_and_seed_tests(mission):
    parallel_api_test(swarm_envs.parallel_env(mission, duration=SHORT), num_cycles=1000)
    parallel_seed_test(lambda: swarm_envs.parallel_env(mission, duration=SHORT))


def test_metadata_agents_and_spaces():
    env = swarm_envs.parallel_env("aac", swarm_size=6)
    assert env.metadata["name"] == "swarm_envs/aac_v0"
    assert env.metadata["render_modes"] == ["human", "rgb_array"] and env.metadata["render_fps"] == 10
    assert env.metadata["is_parallelizable"]
    assert env.possible_agents == [f"epuck_{i}" for i in range(6)] and env.agents == []
    space = env.observation_space("epuck_3")
    assert space is env.observation_space("epuck_3") and space.shape == (22,) and space.dtype == np.float32
    assert (space.low[:19] == 0).all() and (space.high[:19] == 1).all() and space.high[19] == 5
    assert space.high[20] == 50 and space.low[21] == -50
    act = env.action_space("epuck_0")
    assert act is env.action_space("epuck_0") and act.shape == (2,) and (act.low == -1).all()
    with pytest.raises(KeyError, match="epuck_0 .. epuck_5"):
        env.observation_space("robot_1")


@pytest.mark.parametrize("mission", ["aac", "cfa"])
def test_determinism_rollout(mission):
    a = swarm_envs.parallel_env(mission, duration=12)
    b = swarm_envs.parallel_env(mission, duration=12)
    obs_a, rew_a = rollout_pz(a, seed=7, steps=100)
    obs_b, rew_b = rollout_pz(b, seed=7, steps=100)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    obs_c, _ = rollout_pz(b, seed=8, steps=100)
    assert not np.array_equal(obs_a, obs_c)


def test_reset_without_seed_goes_on_reproducibly():
    a, b = swarm_envs.parallel_env("aac"), swarm_envs.parallel_env("aac")
    first_a, _ = a.reset(seed=3)
    second_a, _ = a.reset()
    b.reset(seed=3)
    second_b, _ = b.reset()
    assert not np.array_equal(first_a["epuck_0"], second_a["epuck_0"])
    np.testing.assert_array_equal(second_a["epuck_0"], second_b["epuck_0"])
    c = swarm_envs.parallel_env("aac")
    c.reset()  # seed=None: fresh entropy, still a valid run
    assert len(c.agents) == 20


def test_truncation_not_termination_and_step_after_end():
    env = swarm_envs.parallel_env("aac", duration=0.5)
    with pytest.raises(EpisodeOverError, match="reset"):
        env.step({})
    env.reset(seed=0)
    for t in range(5):
        _, _, terms, truncs, infos = env.step({a: np.ones(2) for a in env.agents})
        assert not any(terms.values())
        assert all(truncs.values()) == (t == 4) and len(truncs) == 20
    assert env.agents == []
    with pytest.raises(EpisodeOverError, match="5 steps"):
        env.step({})
    env.reset(seed=1)
    assert len(env.agents) == 20


@pytest.mark.parametrize("mission", MISSIONS)
def test_rewards_sum_to_F(mission):
    env = swarm_envs.parallel_env(mission, duration=SHORT)
    env.reset(seed=5)
    rewards = []
    while env.agents:
        _, rew, _, _, infos = env.step({a: np.ones(2) for a in env.agents})
        assert len(set(rew.values())) == 1  # every robot gets the swarm's reward
        rewards.append(rew["epuck_0"])
        assert infos["epuck_7"]["F"] == pytest.approx(sum(rewards))
    F = env.engine.scores()[0]
    assert sum(rewards) == pytest.approx(F)
    if mission in ("homing", "cfa"):  # final-state objectives: 0 until the last step
        assert rewards[:-1] == [0.0] * (len(rewards) - 1) and rewards[-1] == pytest.approx(F)


def test_bad_actions_name_the_agent():
    env = swarm_envs.parallel_env("aac", duration=SHORT)
    env.reset(seed=0)
    ok = {a: np.zeros(2) for a in env.agents}
    with pytest.raises(ActionError, match="'epuck_3'.*shape \\(2,\\)"):
        env.step({**ok, "epuck_3": np.zeros(3)})
    with pytest.raises(ActionError, match="'epuck_4'.*NaN"):
        env.step({**ok, "epuck_4": np.array([0.0, np.nan])})
    with pytest.raises(ActionError, match="missing for agent 'epuck_19'"):
        env.step({a: v for a, v in ok.items() if a != "epuck_19"})
    with pytest.raises(ActionError, match="unknown agent 'epuck_99'"):
        env.step({**ok, "epuck_99": np.zeros(2)})
    with pytest.raises(ActionError, match="'epuck_0'"):
        env.step({**ok, "epuck_0": "fast"})
    assert env.engine.t == 0  # nothing was stepped


def test_out_of_range_actions_are_clipped():
    a, b = swarm_envs.parallel_env("aac", duration=SHORT), swarm_envs.parallel_env("aac", duration=SHORT)
    a.reset(seed=2)
    b.reset(seed=2)
    for _ in range(10):
        oa, *_ = a.step({ag: np.array([5.0, -7.0]) for ag in a.agents})
        ob, *_ = b.step({ag: np.array([1.0, -1.0]) for ag in b.agents})
    np.testing.assert_array_equal(oa["epuck_0"], ob["epuck_0"])


def test_unknown_mission_and_unknown_kwargs():
    with pytest.raises(UnknownMissionError, match="Shipped missions: aac, cfa, homing, sac.*Did you mean 'aac'"):
        swarm_envs.parallel_env("aacc")
    with pytest.raises(UnknownMissionError, match="Shipped missions"):
        gym.make("swarm_envs/AAC-v0", mission="nowhere")
    with pytest.raises(MissionError, match="durration.*Did you mean 'duration'"):
        swarm_envs.parallel_env("aac", durration=5)
    with pytest.raises(MissionError, match="max_cycles"):
        gym.make("swarm_envs/AAC-v0", max_cycles=5)
    with pytest.raises(ValueError, match="render_mode"):
        swarm_envs.parallel_env("aac", render_mode="ascii")


def test_user_mission_file(tmp_path: Path):
    text = (MISSIONS_DIR / "aac.toml").read_text().replace('name = "aac"', 'name = "my_aac"')
    text = text.replace("swarm_size = 20", "swarm_size = 7")
    path = tmp_path / "my_aac.toml"
    path.write_text(text)
    env = gym.make("swarm_envs/AAC-v0", mission_file=str(path), duration=SHORT)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (7, 22) and env.unwrapped.mission.name == "my_aac"
    pz = swarm_envs.parallel_env(path, duration=SHORT)
    assert pz.metadata["name"] == "swarm_envs/my_aac_v0" and len(pz.possible_agents) == 7
    envs = gym.make_vec("swarm_envs/AAC-v0", num_envs=2, mission_file=str(path), duration=SHORT)
    assert envs.reset(seed=0)[0].shape == (2, 7, 22)


# --- Gymnasium ------------------------------------------------------------------------------------


@pytest.mark.parametrize("gid", sorted(swarm_envs.GYM_IDS))
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_check_env(gid, render_mode):
    env = gym.make(gid, duration=SHORT, render_mode=render_mode)
    check_env(env.unwrapped)
    assert isinstance(env.unwrapped, SwarmEnv)


def test_gym_env_episode():
    env = gym.make("swarm_envs/Homing-v0", duration=0.5)
    obs, info = env.reset(seed=1)
    assert obs.shape == (20, 22) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert env.action_space.shape == (20, 2)
    for t in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert terminated is False and truncated == (t == 4)
    assert reward == pytest.approx(env.unwrapped.engine.scores()[0]) == info["F"]
    with pytest.raises(EpisodeOverError, match="reset"):
        env.step(env.action_space.sample())
    env.reset()
    with pytest.raises(ActionError, match="shape \\(20, 2\\)"):
        env.step(np.zeros((19, 2)))
    with pytest.raises(ActionError, match="NaN"):
        env.step(np.full((20, 2), np.nan))


def test_faces_replay_the_same_run():
    """Seed s gives the same run in the PettingZoo env, the Gymnasium env and a vector arena seeded s."""
    actions = np.random.default_rng(0).uniform(-1, 1, (20, 20, 2))
    pz = swarm_envs.parallel_env("sac", duration=SHORT)
    g = gym.make("swarm_envs/SAC-v0", duration=SHORT).unwrapped
    v = SwarmVectorEnv(2, "sac", duration=SHORT)
    pz.reset(seed=11)
    g.reset(seed=11)
    v.reset(seed=[11, 12])
    for a in actions:
        o_pz, *_ = pz.step({f"epuck_{i}": a[i] for i in range(20)})
        o_g, *_ = g.step(a)
        o_v, *_ = v.step(np.stack([a, a]))
    np.testing.assert_array_equal(np.stack(list(o_pz.values())), o_g)
    np.testing.assert_array_equal(o_g, o_v[0])
    assert not np.array_equal(o_v[0], o_v[1])


def test_make_vec_native_with_next_step_autoreset():
    envs = gym.make_vec("swarm_envs/AAC-v0", num_envs=4, duration=0.5)
    assert isinstance(envs, VectorEnv) and isinstance(envs.unwrapped, SwarmVectorEnv)
    assert envs.unwrapped.engine.n_arenas == 4  # one batched engine, not copies
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.observation_space.shape == (4, 20, 22) and envs.action_space.shape == (4, 20, 2)
    assert envs.single_observation_space.shape == (20, 22)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 20, 22) and envs.observation_space.contains(obs)
    for t in range(5):
        obs, rew, term, trunc, info = envs.step(envs.action_space.sample())
        assert rew.shape == (4,) and not term.any() and trunc.all() == (t == 4) and not trunc.any() == (t < 4)
        np.testing.assert_array_equal(info["F"], envs.unwrapped.engine.scores())
    final = obs
    obs, rew, term, trunc, info = envs.step(np.full((4, 20, 2), np.nan))  # ignored: new runs start
    assert (rew == 0).all() and not trunc.any() and not term.any() and envs.unwrapped.engine.t == 0
    assert not np.array_equal(obs, final)
    obs, rew, *_ = envs.step(envs.action_space.sample())
    assert envs.unwrapped.engine.t == 1
    envs.close()


def test_make_vec_seeding():
    a = gym.make_vec("swarm_envs/CFA-v0", num_envs=3, duration=SHORT)
    b = gym.make_vec("swarm_envs/CFA-v0", num_envs=3, duration=SHORT)
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    np.testing.assert_array_equal(oa, ob)
    assert not np.array_equal(oa[0], oa[1])  # arenas get independent streams
    with pytest.raises(ValueError, match="one per arena"):
        a.reset(seed=[1, 2])


def test_vector_env_render():
    envs = gym.make_vec("swarm_envs/SAC-v0", num_envs=2, duration=SHORT, render_mode="rgb_array")
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and frames[0].shape == (480, 480, 3) and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[1])


# --- the learner vector face --------------------------------------------------------------------


def test_vec_face_shapes_and_truncation():
    env = SwarmVecEnv("aac", n_arenas=3, duration=0.5, seed=4)
    twin = SwarmVectorEnv(3, "aac", duration=0.5)  # same seeds, no same-step autoreset
    twin.reset(seed=4)
    N = env.n_robots
    obs, info = env.reset()
    assert obs.shape == (3 * N, 22) and obs.dtype == np.float32 and info["seeds"].shape == (3,)
    assert env.num_envs == 3 * N and env.single_action_space.shape == (2,)
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    np.testing.assert_array_equal(env.arena_of[N - 1 : N + 1], [0, 1])
    for t in range(5):
        obs, rew, term, trunc, info = env.step(np.ones((3 * N, 2)))
        twin_obs, twin_rew, *_ = twin.step(np.ones((3, N, 2)))
        np.testing.assert_array_equal(rew[::N], twin_rew)
        assert rew.shape == term.shape == trunc.shape == (3 * N,) and not term.any()
        assert trunc.all() == (t == 4) and trunc.any() == (t == 4)
        for b in range(3):  # every robot gets its arena's reward
            assert (rew[b * N : (b + 1) * N] == rew[b * N]).all()
    assert set(info) >= {"F", "final_obs", "final_F", "final_positions", "seeds"}
    np.testing.assert_array_equal(info["final_obs"], twin_obs.reshape(-1, 22))
    assert not np.array_equal(info["final_obs"], obs)
    np.testing.assert_array_equal(info["F"], info["final_F"])
    np.testing.assert_array_equal(info["final_F"], twin.engine.scores())
    assert env.engine.t == 0  # already reset: obs are the new runs' first observations
    np.testing.assert_array_equal(obs, env.engine.obs.reshape(-1, 22))
    env.step(np.zeros((3 * N, 2)))
    with pytest.raises(ActionError, match="shape"):
        env.step(np.zeros((3, N, 2)))


def test_vec_face_seeds_match_gym_vector_env():
    v = SwarmVecEnv("homing", n_arenas=2, duration=SHORT)
    g = SwarmVectorEnv(2, "homing", duration=SHORT)
    ov, _ = v.reset(seed=9)
    og, _ = g.reset(seed=9)
    np.testing.assert_array_equal(ov, og.reshape(-1, 22))
    with pytest.raises(EpisodeOverError):
        SwarmVecEnv("homing", n_arenas=1).step(np.zeros((20, 2)))


def test_vec_face_reward_fn_hook():
    class Shaping:
        """Mission reward plus a potential difference: Phi = -mean distance of the robots to the centre."""

        def __init__(self):
            self.base = MissionReward()
            self.resets = 0

        def potential(self, engine):
            return -np.linalg.norm(engine.positions, axis=-1).mean(-1)

        def reset(self, engine):
            self.resets += 1
            self.base.reset(engine)
            self.phi = self.potential(engine)

        def __call__(self, engine):
            phi = self.potential(engine)
            r = self.base(engine) + phi - self.phi
            self.phi = phi
            return r

    fn = Shaping()
    env = SwarmVecEnv("aac", n_arenas=2, reward_fn=fn, duration=0.3)
    N = env.n_robots
    env.reset(seed=0)
    assert fn.resets == 1
    start = -np.linalg.norm(env.engine.positions, axis=-1).mean(-1)
    total = np.zeros(2)
    for _ in range(3):
        _, rew, _, trunc, info = env.step(np.ones((2 * N, 2)))
        total += rew[::N]
    assert trunc.all() and fn.resets == 2  # the autoreset told the hook
    end = -np.linalg.norm(info["final_positions"], axis=-1).mean(-1)
    np.testing.assert_allclose(total, info["final_F"] + end - start, rtol=1e-5, atol=1e-5)

    bad = SwarmVecEnv("aac", n_arenas=2, reward_fn=lambda engine: np.zeros(3))
    bad.reset(seed=0)
    with pytest.raises(ValueError, match="one reward per arena"):
        bad.step(np.zeros((2 * N, 2)))
    with pytest.raises(TypeError, match="callable"):
        SwarmVecEnv("aac", reward_fn=3)


def test_mission_return_is_cheap_before_the_end():
    env = SwarmVecEnv("cfa", n_arenas=2, duration=SHORT)
    env.reset(seed=0)
    assert (mission_return(env.engine) == 0).all()  # CFA's F is read from the final state only
