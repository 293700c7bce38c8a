"""The RL libraries take the environments as they are (the ``clients`` extra).

Skipped where the extra is not installed (``pip install -e '.[dev,clients]'``; ``.ci/run``
installs it). Short budgets: these check that each client builds, trains, respects the
masks and is scored, never a learning target.
"""

from __future__ import annotations

import importlib
import warnings

import gymnasium
import numpy as np
import pytest

import aoi_opt  # noqa: F401  (registers the env)
from aoi_opt import evaluate_policy
from aoi_opt.adapter import sb3_policy
from aoi_opt.envs import ENV_ID, parallel_env

sb3 = pytest.importorskip("stable_baselines3")
sb3_contrib = pytest.importorskip("sb3_contrib")
supersuit = pytest.importorskip("supersuit")
torchrl = pytest.importorskip("torchrl")

from sb3_contrib import MaskablePPO  # noqa: E402
from stable_baselines3 import A2C, PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env as sb3_check_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from aoi_opt.envs.sb3 import make_sb3_vec_env  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """The networks are tiny: extra threads only contend (and CI machines are small)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def examples(monkeypatch, request):
    """Import an example script from examples/ by name."""
    monkeypatch.syspath_prepend(str(request.config.rootpath / "examples"))
    return importlib.import_module


# ---------------------------------------------------------------------- Stable-Baselines3
@pytest.mark.parametrize("kwargs", [{"scenario": "small"}, {"scenario": "tiny", "uavs": 2}])
def test_sb3_check_env_without_warnings(kwargs):
    env = gymnasium.make(ENV_ID, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env.unwrapped, warn=True)


@pytest.mark.parametrize("algo", [PPO, A2C])
def test_sb3_trains_on_the_env_as_is_and_is_scored(algo):
    env = gymnasium.make(ENV_ID, scenario="small")
    extra = {"batch_size": 24, "n_epochs": 2} if algo is PPO else {}
    model = algo("MultiInputPolicy", env, n_steps=24, seed=0, **extra)
    model.learn(48)
    instance = env.unwrapped.instance
    score = evaluate_policy(sb3_policy(model), instance, episodes=4)
    assert np.isfinite(score.objective) and score.name == algo.__name__
    # deterministic predictions: the same score again
    again = evaluate_policy(sb3_policy(model), instance, episodes=4)
    np.testing.assert_array_equal(score.objectives, again.objectives)


def test_sb3_vec_env_matches_dummy_vec_env_step_by_step():
    """Same-step autoreset as SB3's own DummyVecEnv over the one-episode env."""
    n, kw = 3, {"scenario": "small", "uavs": 3, "instance_seed": 1}
    native = make_sb3_vec_env(n, **kw)
    dummy = DummyVecEnv([lambda: gymnasium.make(ENV_ID, **kw)] * n)
    assert native.observation_space == dummy.observation_space
    assert native.action_space == dummy.action_space
    obs_n, obs_d = native.reset(), dummy.reset()
    rng = np.random.default_rng(0)
    horizon, returns, ends = native.venv.horizon, np.zeros(n), 0
    for t in range(2 * horizon + 2):
        actions = np.stack([native.action_space.sample() for _ in range(n)])
        actions[:, 0::2] = rng.integers(0, 5, size=(n, 3))  # illegal moves too
        obs_n, rew_n, done_n, info_n = native.step(actions)
        obs_d, rew_d, done_d, info_d = dummy.step(actions)
        returns += rew_n
        for k in obs_d:
            np.testing.assert_array_equal(obs_n[k], obs_d[k])
        np.testing.assert_allclose(rew_n, rew_d, rtol=1e-6)
        np.testing.assert_array_equal(done_n, done_d)
        assert done_n.all() == ((t + 1) % horizon == 0)
        for i in np.flatnonzero(done_n):
            ends += 1
            assert info_n[i]["TimeLimit.truncated"] is True is info_d[i]["TimeLimit.truncated"]
            for k in obs_d:
                np.testing.assert_array_equal(
                    info_n[i]["terminal_observation"][k], info_d[i]["terminal_observation"][k]
                )
            assert info_n[i]["episode"]["l"] == horizon
            assert info_n[i]["episode"]["r"] == pytest.approx(returns[i], rel=1e-5)
            returns[i] = 0.0
    assert ends == 2 * n
    assert obs_n["aoi"].max() > 1  # the episodes after the resets have been played on


def test_sb3_ppo_trains_through_the_native_vector_env():
    env = make_sb3_vec_env(8, scenario="small")
    model = PPO("MultiInputPolicy", env, n_steps=12, batch_size=96, n_epochs=2, seed=0)
    model.learn(192)
    assert model.num_timesteps == 192
    assert len(model.ep_info_buffer) >= 8  # finished episodes were reported
    score = evaluate_policy(sb3_policy(model), env.venv.instance, episodes=4)
    assert np.isfinite(score.objective)


@pytest.mark.parametrize("vector", [False, True], ids=["one-env", "native-vec"])
def test_maskable_ppo_never_plays_an_illegal_move(vector):
    if vector:
        env = make_sb3_vec_env(4, scenario="tiny")  # 3 x 3 with a no-fly cell: many blocked
        instance = env.venv.instance
    else:
        env = gymnasium.make(ENV_ID, scenario="tiny")
        instance = env.unwrapped.instance
    model = MaskablePPO("MultiInputPolicy", env, n_steps=32, batch_size=32, n_epochs=2, seed=0)
    model.learn(64)
    masked = sb3_policy(model, deterministic=False)  # sampling explores every legal move
    score = evaluate_policy(masked, instance, episodes=32)
    assert score.illegal_moves == 0
    # The same network without its masks does ask for illegal moves: the check above can fail.
    untrained = PPO("MultiInputPolicy", env, seed=0)
    unmasked = evaluate_policy(sb3_policy(untrained, deterministic=False), instance, episodes=32)
    assert unmasked.illegal_moves > 0


# ---------------------------------------------------------------------- SuperSuit
def test_supersuit_parameter_sharing_sees_the_agent_index():
    env = parallel_env(scenario="small")
    venv = supersuit.pettingzoo_env_to_vec_env_v1(env)
    venv = supersuit.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="stable_baselines3")
    obs = venv.reset()
    assert venv.num_envs == 2 * env.n_uavs
    np.testing.assert_array_equal(obs["agent"], np.tile(np.eye(env.n_uavs), (2, 1)))
    model = PPO("MultiInputPolicy", venv, n_steps=12, batch_size=48, n_epochs=2)
    model.learn(48)
    score = evaluate_policy(sb3_policy(model), env.instance, episodes=4)
    assert np.isfinite(score.objective)


# ---------------------------------------------------------------------- TorchRL
def test_torchrl_pettingzoo_wrapper_specs_rollout_and_masks():
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    pz = parallel_env(scenario="tiny", uavs=2)
    env = PettingZooWrapper(env=pz, use_mask=True, categorical_actions=True, seed=0)
    check_env_specs(env)
    assert ("uav", "action_mask") in env.observation_spec.keys(True)
    steps = 3 * pz.horizon
    td = env.rollout(steps, break_when_any_done=False)  # random actions from the masked spec
    assert td.batch_size == (steps,)
    illegal = td["next", "uav", "info", "illegal"]
    assert illegal.shape == (steps, 2) and not illegal.any()
    # the mask agrees with the env's own: action a is legal iff its move is
    mask = td["uav", "action_mask"]
    assert not mask.all() and mask.any(dim=-1).all()
    assert td["next", "truncated"].sum() == 3  # one truncation per episode


# ---------------------------------------------------------------------- the examples
EXAMPLES = [
    ("sb3_ppo", ["--steps", "96", "--n-steps", "48"]),
    ("sb3_ppo", ["--algo", "a2c", "--steps", "96", "--n-envs", "4", "--n-steps", "12"]),
    ("sb3_maskable_ppo", ["--steps", "96", "--n-envs", "4", "--n-steps", "12"]),
    ("supersuit_shared_ppo", ["--steps", "96", "--copies", "2", "--n-steps", "12"]),
    ("torchrl_ppo", ["--steps", "240", "--frames-per-batch", "120", "--epochs", "1"]),
]


@pytest.mark.parametrize(
    "name, argv", EXAMPLES, ids=[f"{e[0]}-{i}" for i, e in enumerate(EXAMPLES)]
)
def test_example_trains_and_scores_against_the_optimum(examples, name, argv, capsys):
    result = examples(name).main(argv + ["--episodes", "8"])
    assert result["optimum"] == pytest.approx(1.747598, abs=1e-6)  # small, seed 0 (README)
    assert result["optimum"] <= result["round_robin"]
    assert result["optimum"] <= result["policy"] + 1e-9  # nothing beats the proven optimum
    assert result["gap_to_optimum"] == pytest.approx(result["policy"] / result["optimum"] - 1)
    if name in ("sb3_maskable_ppo", "torchrl_ppo"):
        assert result["illegal_moves"] == 0
    assert "proven optimum" in capsys.readouterr().out
