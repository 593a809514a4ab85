"""PPO designer: the SB3 VecEnv adapter, rewards from objectives, the "ppo" controller family, design().

Short missions (a few seconds) and small batches keep every test fast; the one training test uses a
reward that a shared policy learns in a few thousand robot-steps.
"""

from __future__ import annotations

import importlib.util
import json
import pickle
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from designers import ppo
from designers.base import (
    FinalStateObjective,
    MissionObjective,
    Policy,
    controller_from_json,
    load_controller,
    make_policy,
    save_controller,
)
from designers.evaluator import Evaluator
from designers.ppo import (
    UNTRAINED_MODEL,
    MissionPotential,
    OutcomePotential,
    PositionsPotential,
    PPOConfig,
    PPOPolicySpec,
    SwarmSB3VecEnv,
    coverage_estimate,
    design,
    make_sb3_env,
    objective_reward,
)
from designers.store import DesignStore
from irl.features import landmark_features
from swarm_envs.engine import Engine
from swarm_envs.errors import ControllerError, DesignError
from swarm_envs.mission import load_mission
from swarm_envs.objectives import coverage_score, on_patch
from swarm_envs.vector import MissionReward, SwarmVecEnv

torch.set_num_threads(1)


class Recorder:
    """A reward_fn wrapper keeping what the engine looked like after every step (before autoreset)."""

    def __init__(self, inner):
        self.inner = inner
        self.obs: list[np.ndarray] = []
        self.positions: list[np.ndarray] = []

    def reset(self, engine):
        if hasattr(self.inner, "reset"):
            self.inner.reset(engine)

    def __call__(self, engine):
        self.obs.append(engine.obs.copy())
        self.positions.append(engine.positions.copy())
        return self.inner(engine)


class Forward:
    """An easy reward: the swarm's mean forward speed, as a fraction of 0.12 m/s, per step."""

    def reset(self, engine):
        self.prev = engine.positions.copy()

    def __call__(self, engine):
        d = engine.positions - self.prev
        self.prev = engine.positions.copy()
        heading = np.stack([np.cos(engine.headings), np.sin(engine.headings)], -1)
        return (d * heading).sum(-1).mean(-1) / 0.012


def random_actions(n: int, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1, 1, (n, 2)).astype(np.float32)


# --------------------------------------------------------------------------------------------
# The SB3 VecEnv adapter
# --------------------------------------------------------------------------------------------


def test_adapter_reset_step_shapes_and_spaces() -> None:
    env = make_sb3_env("aac", n_arenas=2, duration=1, seed=0)
    assert isinstance(env, VecEnv)
    assert env.num_envs == 40
    assert env.observation_space.shape == (22,) and env.action_space.shape == (2,)
    assert env.action_space.low.min() == -1 and env.action_space.high.max() == 1
    obs = env.reset()
    assert obs.shape == (40, 22) and obs.dtype == np.float32
    assert all(env.observation_space.contains(o) for o in obs)
    obs, rewards, dones, infos = env.step(random_actions(40, np.random.default_rng(0)))
    assert obs.shape == (40, 22) and rewards.shape == (40,) and rewards.dtype == np.float32
    assert dones.shape == (40,) and dones.dtype == bool and not dones.any()
    assert len(infos) == 40 and all(i == {} for i in infos)
    # credit="robot": each robot is rewarded for its own step on AAC's black disc (0 or 1) ...
    mission, engine = env.env.mission, env.env.engine
    on = on_patch(mission, engine.positions, mission.objective.patch)
    np.testing.assert_array_equal(rewards.reshape(2, 20), on)
    # ... credit="swarm": every robot gets an equal share; either way an arena's rewards sum to its F
    shared = make_sb3_env("aac", n_arenas=2, duration=1, seed=0, credit="swarm")
    shared.reset()
    _, rewards, _, _ = shared.step(random_actions(40, np.random.default_rng(0)))
    share = np.broadcast_to(shared.env.engine.scores()[:, None] / 20, (2, 20))
    np.testing.assert_allclose(rewards.reshape(2, 20), share, rtol=1e-6)
    np.testing.assert_array_equal(shared.env.engine.scores(), on.sum(1))
    with pytest.raises(DesignError, match="credit"):
        make_sb3_env("aac", n_arenas=2, duration=1, credit="team")


def test_adapter_seed_is_staged_for_the_next_reset() -> None:
    env = make_sb3_env("homing", n_arenas=2, duration=1)
    assert env.seed(7) == [7] * 40
    a = env.reset()
    env.seed(7)
    b = env.reset()
    np.testing.assert_array_equal(a, b)
    c = env.reset()  # no staged seed: the generators go on
    assert not np.array_equal(a, c)
    # the batch is seeded like SwarmVecEnv.reset(seed=7), not seed + i
    ref, _ = SwarmVecEnv("homing", n_arenas=2, duration=1).reset(seed=7)
    np.testing.assert_array_equal(a, ref)


def test_adapter_attr_methods_act_on_the_shared_env() -> None:
    env = make_sb3_env("homing", n_arenas=2, duration=1, seed=0)
    assert env.get_attr("n_robots") == [20] * 40
    assert env.get_attr("n_arenas", indices=[0, 5]) == [2, 2]
    assert env.get_attr("render_mode", indices=3) == [None]
    with pytest.raises(AttributeError):
        env.get_attr("no_such_attribute")
    env.set_attr("custom", 3)
    assert env.env.custom == 3
    with pytest.raises(ValueError, match="all of them"):
        env.set_attr("custom", 4, indices=[0, 1])
    assert env.env_method("__repr__", indices=[0, 1, 2]) == [repr(env.env)] * 3
    assert env.env_is_wrapped(object) == [False] * 40
    env.reset()
    assert env.render(size=64).shape == (64, 64, 3)
    env.close()


def test_truncation_dones_terminal_observation_and_fresh_start() -> None:
    mission = load_mission("homing", duration=2)
    rec = Recorder(MissionReward())
    env = SwarmSB3VecEnv(SwarmVecEnv(mission, 3, reward_fn=rec, seed=1))
    B, N, T = 3, 20, mission.steps
    env.reset()
    rng = np.random.default_rng(0)
    totals = np.zeros(B * N)
    for t in range(T):
        obs, rewards, dones, infos = env.step(random_actions(B * N, rng))
        totals += rewards
        if t < T - 1:
            assert not dones.any() and all("terminal_observation" not in i for i in infos)
    # the time limit: every robot done, marked as a truncation, with its own final observation
    assert dones.all()
    final = rec.obs[-1].reshape(B * N, 22)
    for k, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        np.testing.assert_array_equal(info["terminal_observation"], final[k])
        assert ("episode" in info) == (k % N == 0)
    for b in range(B):
        ep = infos[b * N]["episode"]
        assert ep["l"] == T and ep["r"] == pytest.approx(totals[b * N])
    # obs is already the first observation of fresh runs, seeded by the env's generators
    assert env.env.engine.t == 0
    fresh = Engine(mission, B).reset(env.last_seeds).reshape(B * N, 22)
    np.testing.assert_array_equal(obs, fresh)
    assert not np.array_equal(obs, final)
    assert (env.env.engine.positions[..., 1] >= 0.6 - 1e-9).all()  # Homing's start region
    assert len(env.finished) == B
    # and stepping goes on in the new runs
    _, _, dones, _ = env.step(random_actions(B * N, rng))
    assert not dones.any() and env.env.engine.t == 1


def test_sb3_bootstraps_through_the_time_limit() -> None:
    """In SB3's rollout buffer the truncating step's reward gets + gamma V(terminal obs), and nothing is terminal."""
    T = 10

    class Ones:
        def __call__(self, engine):
            return np.ones(engine.n_arenas)

    rec = Recorder(Ones())
    mission = load_mission("homing", duration=1)
    env = SwarmSB3VecEnv(SwarmVecEnv(mission, 1, reward_fn=rec, seed=0))
    model = PPO("MlpPolicy", env, n_steps=T, batch_size=T * 20, gamma=0.9, seed=0, device="cpu")
    _, callback = model._setup_learn(T * 20, callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(env, callback, model.rollout_buffer, n_rollout_steps=T)
    rewards = model.rollout_buffer.rewards  # (T, 20)
    np.testing.assert_allclose(rewards[:-1], 1.0)
    with torch.no_grad():
        v = model.policy.predict_values(model.policy.obs_to_tensor(rec.obs[-1][0])[0]).numpy().ravel()
    np.testing.assert_allclose(rewards[-1], 1.0 + 0.9 * v, rtol=1e-5, atol=1e-6)
    assert np.abs(v).max() > 0  # the test would not see a missing bootstrap otherwise


# --------------------------------------------------------------------------------------------
# Rewards from objectives: increments, and potential-based shaping that telescopes
# --------------------------------------------------------------------------------------------


def test_reward_adapters_are_chosen_by_objective() -> None:
    mission = load_mission("homing")
    assert isinstance(objective_reward(None), MissionPotential)
    assert isinstance(objective_reward(MissionObjective()), MissionPotential)
    fso = FinalStateObjective(landmark_features(mission), np.ones(landmark_features(mission).n_features))
    assert isinstance(objective_reward(fso), PositionsPotential)
    assert isinstance(objective_reward(lambda outcome: outcome.mission_scores), OutcomePotential)
    with pytest.raises(DesignError, match="objective"):
        objective_reward(3)
    for reward in (objective_reward(None), objective_reward(fso)):  # reward_fns travel to other processes
        env = SwarmVecEnv(mission, 1, reward_fn=pickle.loads(pickle.dumps(reward)), duration=1, seed=0)
        env.reset()
        env.step(np.zeros((20, 2)))
    with pytest.raises(RuntimeError, match="before reset"):
        MissionPotential()(Engine(mission, 1))


def run_episode(env: SwarmVecEnv, seed: int, actions=None):
    """Sum of the per-arena rewards of one run, its start positions and infos of the last step."""
    obs, _ = env.reset(seed=seed)
    start = env.engine.positions.copy()
    rng = np.random.default_rng(seed)
    total = np.zeros(env.n_arenas)
    while True:
        a = random_actions(env.num_envs, rng) if actions is None else actions(obs)
        obs, rew, _, trunc, infos = env.step(a)
        total += rew.reshape(env.n_arenas, env.n_robots).sum(1, dtype=float)  # robots' shares sum to the arena's
        if trunc.all():
            return total, start, infos


def test_homing_shaping_telescopes_to_F_minus_its_start() -> None:
    """Homing's F as a potential: robots placed around the home disc's edge cross it back and forth."""
    mission = load_mission("homing", duration=4)
    engine = Engine(mission, 4)
    rng = np.random.default_rng(3)
    center = np.asarray(mission.patches[mission.objective.patch].center)
    angles = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    ring = center + 0.3 * np.stack([np.cos(angles), np.sin(angles)], -1)
    start = np.broadcast_to(ring, (4, 20, 2)) + rng.uniform(-0.04, 0.04, (4, 20, 2))
    engine.reset([1, 2, 3, 4], positions=start)
    shared, own = MissionPotential(), MissionPotential(per_robot=True)
    shared.reset(engine)
    own.reset(engine)
    f0 = engine.scores().copy()
    on0 = on_patch(mission, engine.positions, mission.objective.patch)
    total, total_own, changed = np.zeros((4, 20)), np.zeros((4, 20)), 0
    while not engine.done:
        engine.step(rng.uniform(-1, 1, (4, 20, 2)))
        r, r_own = shared(engine), own(engine)
        changed += int(np.any(r != 0))
        total += r
        total_own += r_own
    assert changed > 0 and f0.max() > 0  # the shaping is dense, not one reward at the end
    np.testing.assert_allclose(total.sum(1), engine.scores() - f0, atol=1e-9)
    np.testing.assert_allclose(shared.final_value, engine.scores())
    # per robot: +1 on entering the disc, -1 on leaving, so each robot's sum is its own change
    on = on_patch(mission, engine.positions, mission.objective.patch)
    np.testing.assert_array_equal(total_own, on.astype(float) - on0)
    assert np.abs(total_own).max() == 1 and np.any(total_own != total)
    np.testing.assert_allclose(own.final_value, engine.scores())


def test_final_state_objective_shaping_telescopes() -> None:
    mission = load_mission("aac", duration=3)
    fmap = landmark_features(mission)
    w = np.random.default_rng(0).normal(size=fmap.n_features)
    objective = FinalStateObjective(fmap, w / np.linalg.norm(w))
    env = SwarmVecEnv(mission, 3, reward_fn=objective_reward(objective))
    total, start, infos = run_episode(env, seed=5)
    expected = objective.of_positions(infos["final_positions"]) - objective.of_positions(start)
    assert np.abs(expected).max() > 1e-3
    np.testing.assert_allclose(total, expected, rtol=1e-4, atol=1e-5)  # rewards are float32


def test_cumulative_F_rewards_are_its_increments() -> None:
    mission = load_mission("aac", duration=3)
    env = SwarmVecEnv(mission, 2, reward_fn=objective_reward(MissionObjective()))
    total, _, infos = run_episode(env, seed=2, actions=lambda obs: np.zeros((40, 2)))
    assert infos["final_F"].max() > 0
    np.testing.assert_array_equal(total, infos["final_F"])  # per robot (0/1 a step), summed: exact


def test_cumulative_per_robot_rewards_count_each_robots_steps_on_the_target() -> None:
    mission = load_mission("aac", duration=4)
    engine = Engine(mission, 2)
    engine.reset([3, 4])
    reward = objective_reward(MissionObjective())  # credit="robot"
    reward.reset(engine)
    rng = np.random.default_rng(0)
    total, steps_on = np.zeros((2, 20)), np.zeros((2, 20))
    while not engine.done:
        engine.step(rng.uniform(-1, 1, (2, 20, 2)))
        total += reward(engine)
        steps_on += on_patch(mission, engine.positions, mission.objective.patch)
    assert steps_on.max() > 0 and steps_on.min() == 0
    np.testing.assert_array_equal(total, steps_on)
    np.testing.assert_array_equal(total.sum(1), engine.scores())


def test_cfa_coarse_potential_telescopes_to_exact_F() -> None:
    mission = load_mission("cfa", duration=2)
    env = SwarmVecEnv(mission, 2, reward_fn=objective_reward(MissionObjective(), coverage_grid=0.1))
    total, start, infos = run_episode(env, seed=4)
    np.testing.assert_allclose(total, infos["final_F"] - coverage_score(mission, start), atol=1e-3)
    # the coarse grid is close to the exact 2 cm one, on the same positions
    for pos in (start, infos["final_positions"]):
        np.testing.assert_allclose(coverage_estimate(mission, pos, 0.1), coverage_score(mission, pos), atol=1.0)
        np.testing.assert_allclose(coverage_estimate(mission, pos, 0.02), coverage_score(mission, pos), atol=1e-9)


# --------------------------------------------------------------------------------------------
# Training: a shared policy learns an easy reward
# --------------------------------------------------------------------------------------------


def deterministic_return(model: PPO, env: SwarmSB3VecEnv, seed: int) -> float:
    env.seed(seed)
    obs, total = env.reset(), np.zeros(env.num_envs)
    while True:
        actions, _ = model.predict(obs, deterministic=True)
        obs, rewards, dones, _ = env.step(actions)
        total += rewards
        if dones.all():
            return float(total.mean())


def test_training_improves_the_return() -> None:
    env = SwarmSB3VecEnv(SwarmVecEnv("homing", 4, reward_fn=Forward(), duration=5))
    model = PPO(
        "MlpPolicy", env, n_steps=25, batch_size=500, n_epochs=5, learning_rate=1e-3, seed=0, device="cpu",
        policy_kwargs={"net_arch": [32, 32]},
    )  # fmt: skip
    before = np.mean([deterministic_return(model, env, s) for s in (101, 102)])
    model.learn(10_000)
    after = np.mean([deterministic_return(model, env, s) for s in (101, 102)])
    # 50 steps: a return of 50 is every robot at full speed all the time; untrained ~0
    assert abs(before) < 2 and after > before + 5, (before, after)


# --------------------------------------------------------------------------------------------
# The "ppo" controller family
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved_model(tmp_path_factory) -> Path:
    env = make_sb3_env("homing", n_arenas=1, duration=1, seed=0)
    model = PPO("MlpPolicy", env, n_steps=10, batch_size=200, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    # move the policy's mean away from 0 so that actions differ from robot to robot
    with torch.no_grad():
        for p in model.policy.action_net.parameters():
            p.normal_(0, 1.0)
    path = tmp_path_factory.mktemp("ppo_model") / "model.zip"
    model.save(path)
    return path


def test_spec_json_round_trip_and_errors(saved_model: Path, tmp_path: Path) -> None:
    spec = PPOPolicySpec(str(saved_model))
    save_controller(spec, tmp_path / "controller.json")
    assert load_controller(tmp_path / "controller.json") == spec
    assert load_controller(tmp_path) == spec  # a design directory
    assert controller_from_json({"family": "ppo", "model_path": str(saved_model)}) == spec
    missing = tmp_path / "nowhere" / "model.zip"
    with pytest.raises(ControllerError, match=str(missing)):
        PPOPolicySpec.from_json({"model_path": str(missing)})
    with pytest.raises(ControllerError, match="unknown key"):
        PPOPolicySpec.from_json({"model_path": str(saved_model), "extra": 1})
    with pytest.raises(ControllerError, match="model_path"):
        PPOPolicySpec.from_json({"model_path": 3})
    garbage = tmp_path / "garbage.zip"
    garbage.write_text("not a model")
    with pytest.raises(ControllerError, match="garbage.zip"):
        make_policy([PPOPolicySpec(str(garbage))])


def test_policy_runs_the_model_in_one_batch(saved_model: Path) -> None:
    spec = PPOPolicySpec(str(saved_model))
    policy = make_policy([spec, spec, spec])
    assert isinstance(policy, Policy)
    policy.reset(20, [1, 2, 3])
    obs = Engine(load_mission("aac"), 3).reset([1, 2, 3])
    actions = policy.act(obs)
    assert actions.shape == (3, 20, 2) and actions.dtype == np.float32
    assert np.abs(actions).max() <= 1 and np.std(actions) > 0
    expected, _ = PPO.load(saved_model, device="cpu").predict(obs.reshape(-1, 22), deterministic=True)
    np.testing.assert_allclose(actions, expected.reshape(3, 20, 2), rtol=1e-6)
    assert ppo.load_model(saved_model) is ppo.load_model(saved_model)  # cached
    with pytest.raises(ValueError, match="shape"):
        policy.act(obs[:2])


def test_evaluator_runs_a_saved_ppo_controller(saved_model: Path, tmp_path: Path) -> None:
    save_controller(PPOPolicySpec(str(saved_model)), tmp_path / "controller.json")
    spec = load_controller(tmp_path)
    mission = load_mission("aac", duration=2)
    with Evaluator(mission, workers=1) as ev:
        a = ev.run([spec] * 3, [1, 2, 3]).mission_scores
        b = ev.run([spec] * 3, [1, 2, 3]).mission_scores
    assert a.shape == (3,)
    np.testing.assert_array_equal(a, b)  # deterministic policy, same seeds


# --------------------------------------------------------------------------------------------
# design(): budget, store, checkpoints, resume
# --------------------------------------------------------------------------------------------

TINY = PPOConfig(n_arenas=2, n_steps=10, batch_size=100, n_epochs=2, net_arch=(16,), checkpoint_every=2, eval_runs=2)


def tiny_design(out: Path | None, budget: int, *, resume: bool = False, config: PPOConfig = TINY, objective=None):
    mission = load_mission("homing", duration=2)  # 20 steps: one run = 400 robot-steps = one rollout
    with Evaluator(mission, workers=1) as ev:
        return design(
            mission, objective or MissionObjective(), budget, 3, ev,
            out_dir=out, resume=resume, progress=False, config=config,
        )  # fmt: skip


def test_design_writes_the_directory_and_resume_continues(tmp_path: Path) -> None:
    out = tmp_path / "design"
    first = tiny_design(out, 2)
    store = DesignStore(out)
    assert [r["runs"] for r in store.history()] == [2.0]
    for name in (
        "meta.json",
        "state.pkl",
        "history.jsonl",
        "controller.json",
        "scores.json",
        "model.zip",
        "untrained.zip",
    ):
        assert (out / name).is_file(), name
    assert (out / "vecnormalize.pkl").is_file()
    spec = load_controller(out)
    assert spec == first.controller and Path(spec.model_path).is_absolute()
    assert Path(spec.model_path) == (out / "model.zip").resolve()
    assert np.isfinite(first.score) and store.read_scores()["score"] == pytest.approx(first.score)
    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == 2 * 400

    with pytest.raises(DesignError, match="resume=True"):
        tiny_design(out, 2)
    with pytest.raises(DesignError, match="config"):
        tiny_design(out, 4, resume=True, config=replace(TINY, n_epochs=3))

    resumed = tiny_design(out, 5, resume=True)  # a larger budget continues the same design
    assert [r["runs"] for r in resumed.history] == [2.0, 4.0, 5.0]
    assert [r["runs"] for r in store.history()] == [2.0, 4.0, 5.0]
    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == 5 * 400
    # one rollout (10 steps) is half a run of each of the 2 arenas: the last record finished none
    assert [r["episodes"] for r in resumed.history] == [2, 2, 0]
    assert np.isnan(resumed.history[-1]["mean_F"]) and "losses/value_loss" in resumed.history[-1]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["model_0000005.zip", "vecnormalize_0000005.pkl"]
    # the exploration noise kept its scale through training and resume (learn_std=False)
    log_std = PPO.load(out / "model.zip", device="cpu").policy.log_std.detach()
    torch.testing.assert_close(log_std, torch.full_like(log_std, TINY.log_std_init))


def test_learn_std_trains_the_noise_scale_only_when_asked() -> None:
    def log_std_after_training(learn_std: bool) -> torch.Tensor:
        config = replace(TINY, learn_std=learn_std)
        model = ppo.new_model(make_sb3_env("homing", n_arenas=2, duration=2, seed=0), config, seed=0)
        model.learn(2 * config.rollout_size(20))
        return model.policy.log_std.detach()

    frozen, trained = log_std_after_training(False), log_std_after_training(True)
    torch.testing.assert_close(frozen, torch.zeros_like(frozen))
    assert (trained - frozen).abs().max() > 1e-4


def test_interrupted_design_resumes_from_its_last_checkpoint(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "design"
    real_learn, calls = PPO.learn, []

    def interrupted(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_learn(self, *args, **kwargs)

    monkeypatch.setattr(PPO, "learn", interrupted)
    with pytest.raises(KeyboardInterrupt):
        tiny_design(out, 4)
    monkeypatch.setattr(PPO, "learn", real_learn)
    assert DesignStore(out).load_state()["timesteps"] == 2 * 400
    assert not (out / "controller.json").exists()
    result = tiny_design(out, 4, resume=True)
    assert [r["runs"] for r in result.history] == [2.0, 4.0]
    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == 4 * 400


def test_design_with_a_final_state_objective_and_no_out_dir() -> None:
    mission = load_mission("homing")
    fmap = landmark_features(mission)
    objective = FinalStateObjective(fmap, np.ones(fmap.n_features) / np.sqrt(fmap.n_features))
    result = tiny_design(None, 2, objective=objective, config=replace(TINY, eval_runs=0))
    path = Path(result.controller.model_path)
    assert path.is_file() and (path.parent / "controller.json").is_file()  # a kept temporary directory
    assert result.history[-1]["mean_objective"] == pytest.approx(result.score)
    assert np.isfinite(result.score)
    shutil.rmtree(path.parent)


@pytest.mark.parametrize(
    "field, bad",
    [
        ("n_arenas", 0), ("n_steps", 1.5), ("batch_size", 1), ("n_epochs", 0), ("learning_rate", -1.0),
        ("gamma", 1.5), ("gae_lambda", 2.0), ("clip_range", 0), ("ent_coef", -0.1), ("vf_coef", float("nan")),
        ("max_grad_norm", 0), ("net_arch", (64, 0)), ("log_std_init", "x"), ("learn_std", 0), ("credit", "team"),
        ("use_sde", 1), ("sde_sample_freq", 0), ("normalize_reward", None), ("coverage_grid", 0),
        ("checkpoint_every", 0),
        ("eval_runs", -1), ("device", "tpu"), ("torch_threads", 0),
    ],
)  # fmt: skip
def test_config_rejects_every_bad_parameter(field: str, bad) -> None:
    with pytest.raises(DesignError, match=f"'{field}' parameter of PPOConfig"):
        replace(PPOConfig(), **{field: bad}).validate()


def test_design_rejects_bad_budget_and_batch() -> None:
    with pytest.raises(DesignError, match="budget"):
        tiny_design(None, 0)
    with pytest.raises(DesignError, match="batch_size"):
        tiny_design(None, 1, config=replace(TINY, batch_size=10_000))


# --------------------------------------------------------------------------------------------
# The example and the benchmark, with tiny budgets
# --------------------------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]


def test_example_script_runs(tmp_path: Path) -> None:
    out = tmp_path / "m.zip"
    script = ROOT / "examples" / "train_sb3_ppo.py"
    done = subprocess.run([sys.executable, str(script), "8000", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "trained 8000 robot-steps" in done.stdout
    assert load_controller(out.with_suffix(".json")) == PPOPolicySpec(str(out))


@pytest.mark.filterwarnings("ignore:You have specified a mini-batch size")
def test_benchmark_measures_a_row() -> None:
    spec = importlib.util.spec_from_file_location("bench_ppo", ROOT / "benchmarks" / "ppo.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    row = bench.measure("homing", 1, rollouts=1, engine_steps=5)
    assert row["engine"] > 0 and row["vec"] > 0 and row["ppo"] > 0 and 0 < row["collect"] < 1


def test_ablation_benchmark_trains_a_variant(tmp_path) -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))  # the benchmark imports its sibling, common.py
    try:
        spec = importlib.util.spec_from_file_location("bench_ppo_ablation", ROOT / "benchmarks" / "ppo_ablation.py")
        bench = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(bench)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    model = Path(bench.train("homing", 1, 1, "swarm", False, tmp_path))
    assert model.exists() and (model.parent / UNTRAINED_MODEL).exists()
    config = json.loads((model.parent / "meta.json").read_text())["config"]
    assert config["credit"] == "swarm" and config["use_sde"] is False
    assert bench.train("homing", 1, 1, "swarm", False, tmp_path) == str(model)  # stored: reused
