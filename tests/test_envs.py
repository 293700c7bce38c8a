"""The gymnasium and PettingZoo environments: official checkers and agreement with the simulator."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import aoi_opt
from aoi_opt import (
    HOVER,
    Plan,
    Scenario,
    SwarmSimulator,
    check_policy,
    evaluate_plan,
    evaluate_policy,
    make_instance,
)
from aoi_opt.adapter import ObservationPolicy
from aoi_opt.envs import (
    ENV_ID,
    EnvArgumentError,
    UAVSwarmEnv,
    UAVSwarmVectorEnv,
    decode_action,
    encode_action,
    parallel_env,
)
from aoi_opt.errors import ScenarioError
from aoi_opt.geometry import MOVES

N, S, E, W = 0, 1, 2, 3

# Every configuration the checkers run over: (id, kwargs).
CONFIGS = [
    ("small", {"scenario": "small", "instance_seed": 0}),
    ("tiny", {"scenario": "tiny", "instance_seed": 1}),
    (
        "grid4x3",
        {
            "scenario": "tiny",
            "grid_x": 4,
            "grid_y": 3,
            "uavs": 2,
            "no_fly": [],
            "instance_seed": 2,
        },
    ),
    ("paper-u3", {"scenario": "paper", "uavs": 3, "instance_seed": 0}),
    ("small-device", {"scenario": "small", "aoi_resolution": "device"}),
    ("small-random-start", {"scenario": "small", "uavs": 3, "start": "random"}),
]
CONFIG_IDS = [c[0] for c in CONFIGS]
CONFIG_KW = [c[1] for c in CONFIGS]


def _move_mask(obs, n_clusters):
    """The move part of the centralised mask, shape (U, 5) (the layout is per UAV 5 + C)."""
    return obs["action_mask"].reshape(-1, 5 + n_clusters)[:, :5]


def _joint(pairs):
    """The flat joint action [move_0, cluster_0, ...] of rows (move, cluster)."""
    return np.asarray(pairs, dtype=np.int64).ravel()


def _masked_joint_action(obs, rng, n_clusters):
    """A uniformly random legal (move, cluster) per UAV from the centralised observation."""
    mask = _move_mask(obs, n_clusters).astype(bool)
    moves = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
    clusters = rng.integers(0, n_clusters, size=len(mask))
    return _joint(np.stack([moves, clusters], axis=1))


# ---------------------------------------------------------------------- registration & checkers
def test_make_after_import_aoi_opt():
    assert ENV_ID in gymnasium.registry
    env = gymnasium.make("aoi_opt/UAVSwarm-v1", scenario="small", instance_seed=0, uavs=3)
    assert isinstance(env.unwrapped, UAVSwarmEnv)
    obs, _ = env.reset(seed=0)
    C = env.unwrapped.instance.scenario.n_clusters
    assert obs["cells"].shape == (6,)
    assert obs["aoi"].shape == (C,)
    assert obs["action_mask"].shape == (3 * (5 + C),)
    assert env.action_space.shape == (6,)
    assert env.unwrapped.instance.scenario.uavs == 3
    assert aoi_opt.envs.register_envs() is None  # idempotent, no "overriding" warning
    env.close()


def test_v0_is_retired_and_names_v1():
    with pytest.warns(DeprecationWarning), pytest.raises(gymnasium.error.DeprecatedEnv, match="v1"):
        gymnasium.make("aoi_opt/UAVSwarm-v0", scenario="small")


@pytest.mark.parametrize("kwargs", CONFIG_KW, ids=CONFIG_IDS)
def test_gymnasium_check_env(kwargs):
    env = gymnasium.make(ENV_ID, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("kwargs", CONFIG_KW, ids=CONFIG_IDS)
def test_pettingzoo_parallel_api(kwargs):
    env = parallel_env(**kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=200)
    parallel_seed_test(lambda: parallel_env(**kwargs), num_cycles=50)


# ---------------------------------------------------------------------- centralised env
def test_episode_return_is_minus_T_times_plan_objective():
    env = UAVSwarmEnv(scenario="small", uavs=3, instance_seed=4)
    inst, T = env.instance, env.horizon
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    played, total, steps = [], 0.0, 0
    while True:
        action = _masked_joint_action(obs, rng, env.n_clusters)
        played.append(action)
        obs, reward, terminated, truncated, info = env.step(action)
        assert not terminated
        assert reward == pytest.approx(-info["cost"], abs=0)
        assert info["cost"] == pytest.approx(info["aoi_term"] + info["power_term"], rel=1e-12)
        total += reward
        steps += 1
        if truncated:
            break
    assert steps == T
    played = np.array(played).reshape(T, -1, 2)  # (T, U, 2)
    plan = Plan(played[..., 0], played[..., 1], instance_digest=inst.digest)
    score = evaluate_plan(inst, plan)
    assert abs(total - (-T * score.objective)) <= 1e-9 * max(1.0, T * score.objective)


def test_truncation_only_at_horizon_and_reset_needed_after():
    env = UAVSwarmEnv(scenario="tiny")
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2, dtype=np.int64))
    env.reset(seed=1)
    hover = _joint([[HOVER, 0]])
    for t in range(1, env.horizon + 1):
        _, _, terminated, truncated, info = env.step(hover)
        assert info["frame"] == t
        assert terminated is False
        assert truncated is (t == env.horizon)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(hover)
    obs, reset_info = env.reset()
    assert reset_info.keys() == info.keys()  # reset infos hold the keys of step infos
    assert reset_info["frame"] == 0 and reset_info["cost"] == 0.0
    assert not reset_info["illegal"].any() and not reset_info["served"].any()
    assert np.all(obs["aoi"] == env.instance.scenario.a_init)


def test_illegal_move_taken_as_hover_and_reported():
    # small: 5 x 5, BS cell (2, 2), no-fly (3, 3). UAV 0 goes N to (2, 3); E then enters (3, 3).
    env = UAVSwarmEnv(scenario="small", uavs=2)
    env.reset(seed=0)
    obs, *_ = env.step(_joint([[N, 0], [S, 1]]))
    assert obs["cells"].tolist() == [2, 3, 2, 1]
    mask = obs["action_mask"].tolist()  # per UAV: 5 moves then C clusters
    assert mask[: 5 + env.n_clusters] == [1, 1, 0, 1, 1] + [1] * env.n_clusters  # E is no-fly
    np.testing.assert_array_equal(env.action_masks(), obs["action_mask"].astype(bool))
    before = env.state

    obs_bad, r_bad, _, _, info_bad = env.step(_joint([[E, 2], [W, 3]]))
    assert info_bad["illegal"].tolist() == [True, False]
    assert obs_bad["cells"].tolist() == [2, 3, 1, 1]

    env.state = before  # replay the same frame with an explicit hover
    obs_h, r_h, _, _, info_h = env.step(_joint([[HOVER, 2], [W, 3]]))
    assert info_h["illegal"].tolist() == [False, False]
    assert r_bad == r_h
    for key in ("cells", "aoi", "action_mask"):
        np.testing.assert_array_equal(obs_bad[key], obs_h[key])
    np.testing.assert_array_equal(info_bad["rewards"], info_h["rewards"])


def test_off_grid_move_is_illegal():
    env = UAVSwarmEnv(scenario="tiny")  # 3 x 3, start (1, 1)
    env.reset(seed=0)
    env.step(_joint([[S, 0]]))
    obs, _, _, _, info = env.step(_joint([[S, 0]]))
    assert info["illegal"].tolist() == [True]
    assert obs["cells"].tolist() == [1, 0]
    assert _move_mask(obs, env.n_clusters).tolist() == [[1, 0, 1, 1, 1]]


def test_mask_and_cells_follow_the_grid_tables():
    env = UAVSwarmEnv(scenario="small", uavs=4, start="random", instance_seed=3)
    grid = env.instance.grid
    obs, _ = env.reset(seed=5)
    seen_blocked = False
    for _ in range(env.horizon):
        flat = env.state.cells[0]
        np.testing.assert_array_equal(obs["cells"], grid.coords[flat].ravel())
        moves_mask = _move_mask(obs, env.n_clusters)
        np.testing.assert_array_equal(moves_mask, grid.legal[flat].astype(np.int8))
        assert obs["action_mask"].reshape(env.n_uavs, -1)[:, 5:].all()  # every cluster allowed
        seen_blocked |= not moves_mask.all()
        prev = obs["cells"].reshape(-1, 2)
        action = env.action_space.sample()  # unmasked: illegal moves happen
        obs, _, _, _, info = env.step(action)
        # each UAV moved by its move's offset, or stayed when the move was illegal
        expect = prev + np.where(info["illegal"][:, None], 0, MOVES[action[0::2]])
        np.testing.assert_array_equal(obs["cells"].reshape(-1, 2), expect)
    assert seen_blocked  # the test exercised blocked moves


def test_device_resolution_matches_clusters():
    kw = {"scenario": "small", "uavs": 3, "instance_seed": 7}
    env_c = UAVSwarmEnv(**kw)
    env_d = UAVSwarmEnv(aoi_resolution="device", **kw)
    inst = env_d.instance
    assert env_d.observation_space["aoi"].shape == (inst.scenario.devices,)
    obs_c, _ = env_c.reset(seed=0)
    obs_d, _ = env_d.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(env_c.horizon):
        np.testing.assert_array_equal(obs_d["aoi"], obs_c["aoi"][inst.cluster_of_device])
        assert obs_d["aoi"] in env_d.observation_space["aoi"]
        a = _masked_joint_action(obs_c, rng, env_c.n_clusters)
        obs_c, r_c, *_ = env_c.step(a)
        obs_d, r_d, *_ = env_d.step(a)
        assert r_c == r_d
    # devices of one cluster share one age; different clusters can differ
    for k in range(inst.n_clusters):
        assert np.unique(obs_d["aoi"][inst.cluster_of_device == k]).size == 1
    assert np.unique(obs_d["aoi"]).size > 1


def test_bad_arguments_raise_named_errors():
    with pytest.raises(EnvArgumentError, match="aoi_resolution"):
        UAVSwarmEnv(scenario="tiny", aoi_resolution="cell")
    with pytest.raises(EnvArgumentError, match="render_mode"):
        UAVSwarmEnv(scenario="tiny", render_mode="human")
    with pytest.raises(ScenarioError, match="uavz"):
        UAVSwarmEnv(scenario="tiny", uavz=2)
    inst = make_instance(Scenario.preset("tiny"), seed=0)
    with pytest.raises(EnvArgumentError, match="instance"):
        UAVSwarmEnv(instance=inst, uavs=2)
    env = UAVSwarmEnv(scenario="tiny")
    env.reset(seed=0)
    bads = (
        np.array([5, 0]),
        np.array([0, env.n_clusters]),
        np.zeros(4, int),
        np.zeros((1, 2), int),
    )
    for bad in bads:
        with pytest.raises(EnvArgumentError, match="action"):
            env.step(bad)


def test_instance_toml_and_scenario_object(tmp_path):
    inst = make_instance(Scenario.preset("small", uavs=3), seed=11)
    env = UAVSwarmEnv(instance=inst, scenario="paper")  # the instance wins
    assert env.instance is inst
    path = tmp_path / "s.toml"
    path.write_text('preset = "tiny"\nuavs = 2\n')
    env = UAVSwarmEnv(scenario=path, instance_seed=3)
    assert env.instance.scenario == Scenario.preset("tiny", uavs=2)
    assert env.instance.digest == make_instance(Scenario.preset("tiny", uavs=2), 3).digest
    env = UAVSwarmEnv(scenario=Scenario.preset("tiny"), horizon=9)
    assert env.horizon == 9


def test_ansi_render_shows_uavs_no_fly_and_ages():
    env = gymnasium.make(ENV_ID, scenario="small", uavs=2, render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    rows = text.splitlines()
    assert "*2" in text  # both UAVs in the BS cell
    # the row of j = 3 holds the no-fly cell (3, 3) in column i = 3
    row_j3 = next(r for r in rows if r.startswith("  3 |"))
    assert row_j3.split("|")[1].split()[3] == "#"
    env.step(_joint([[N, 0], [S, 1]]))
    text = env.render()
    assert "frame 1/12" in text and "ages 1 1 2 2" in text
    env.close()


# ---------------------------------------------------------------------- parallel env
def test_parallel_rewards_match_simulator():
    kw = {"scenario": "small", "uavs": 3, "instance_seed": 5}
    env = parallel_env(**kw)
    sim = SwarmSimulator(env.instance)
    C = env.n_clusters
    obs, _ = env.reset(seed=3)
    state = sim.reset(1)
    rng = np.random.default_rng(2)
    frames = 0
    while env.agents:
        acts = {a: int(rng.integers(0, 5 * C)) for a in env.agents}  # illegal moves too
        moves, clusters = decode_action(np.array([acts[a] for a in env.possible_agents]), C)
        ref = sim.step(state, moves[None], clusters[None])
        state = ref.state
        live = list(env.agents)
        obs, rewards, terms, truncs, infos = env.step(acts)
        frames += 1
        for u, a in enumerate(live):
            assert rewards[a] == ref.rewards[0, u]
            assert infos[a]["illegal"] == ref.illegal[0, u]
            assert infos[a]["uav_power"] == ref.uav_power[0, u]
            assert infos[a]["bs_gain"] == ref.bs_gain[0, u]
            assert infos[a]["cost"] == ref.cost[0]
            assert terms[a] is False
            assert truncs[a] is (frames == env.horizon)
            np.testing.assert_array_equal(
                obs[a]["cell"], env.instance.grid.coords[state.cells[0, u]]
            )
            np.testing.assert_array_equal(obs[a]["aoi"], state.ages[0].astype(np.float32))
            np.testing.assert_array_equal(obs[a]["agent"], np.eye(len(live))[u])
            np.testing.assert_array_equal(
                obs[a]["action_mask"], np.repeat(ref.legal[0, u], C).astype(np.int8)
            )
        st = env.state()
        assert st in env.state_space
        np.testing.assert_array_equal(
            st[: 2 * len(live)], env.instance.grid.coords[state.cells[0]].ravel()
        )
    assert frames == env.horizon
    assert env.agents == []
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step({})


def test_parallel_mask_marks_every_cluster_of_a_legal_move():
    env = parallel_env(scenario="tiny")  # 3 x 3, start (1, 1), no-fly (2, 2)
    C = env.n_clusters
    env.reset(seed=0)
    obs, *_ = env.step({"uav_0": env.encode_action(N, 0)})  # to (1, 2): E enters (2, 2)
    mask = obs["uav_0"]["action_mask"]
    for a in range(5 * C):
        move, _ = env.decode_action(a)
        assert mask[a] == (move not in (N, E))  # N leaves the grid, E is no-fly
    _, _, _, _, infos = env.step({"uav_0": env.encode_action(E, 1)})
    assert infos["uav_0"]["illegal"] is True


def test_parallel_device_resolution_and_missing_action():
    env = parallel_env(scenario="small", aoi_resolution="device")
    inst = env.instance
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step({"uav_0": encode_action(HOVER, 1, env.n_clusters), "uav_1": 3})
    ages = obs["uav_0"]["aoi"]
    assert ages.shape == (inst.scenario.devices,)
    clusters = inst.cluster_of_device
    np.testing.assert_array_equal(ages[clusters == 1], 1.0)
    assert env.decode_action(3) == (N, 3)  # uav_1 served cluster 3; clusters 0 and 2 aged
    np.testing.assert_array_equal(ages[clusters == 3], 1.0)
    assert np.all(ages[(clusters == 0) | (clusters == 2)] == 2.0)
    assert env.state().shape == env.state_space.shape
    with pytest.raises(EnvArgumentError, match="uav_1"):
        env.step({"uav_0": 0})
    with pytest.raises(EnvArgumentError, match="actions"):
        env.step({"uav_0": 0, "uav_1": 5 * env.n_clusters})


def test_encode_decode_round_trip():
    for C in (1, 2, 12):
        acts = np.arange(5 * C)
        moves, clusters = decode_action(acts, C)
        assert moves.max() == 4 and clusters.max() == C - 1
        np.testing.assert_array_equal(encode_action(moves, clusters, C), acts)
        for a in range(5 * C):
            m, k = decode_action(a, C)
            assert isinstance(m, int) and encode_action(m, k, C) == a
    with pytest.raises(EnvArgumentError):
        encode_action(5, 0, 3)
    with pytest.raises(EnvArgumentError):
        encode_action(0, 3, 3)
    with pytest.raises(EnvArgumentError):
        decode_action(15, 3)


def test_seeded_reset_makes_space_sampling_reproducible():
    env = UAVSwarmEnv(scenario="small", uavs=3)
    draws = []
    for _ in range(2):
        env.reset(seed=13)
        draws.append(np.stack([env.action_space.sample() for _ in range(5)]))
    np.testing.assert_array_equal(draws[0], draws[1])
    env.reset(seed=14)
    assert not np.array_equal(np.stack([env.action_space.sample() for _ in range(5)]), draws[0])
    par = parallel_env(scenario="small", uavs=3)
    par.reset(seed=13)
    first = [par.action_space(a).sample() for a in par.agents]
    par.reset(seed=13)
    assert [par.action_space(a).sample() for a in par.agents] == first


def test_parallel_reset_infos_hold_the_step_keys():
    env = parallel_env(scenario="small")
    _, reset_infos = env.reset(seed=0)
    _, _, _, _, step_infos = env.step({a: 0 for a in env.agents})
    for a in env.possible_agents:
        assert reset_infos[a].keys() == step_infos[a].keys()
        assert reset_infos[a]["frame"] == 0 and reset_infos[a]["illegal"] is False


# ---------------------------------------------------------------------- vector env
def _random_joint_actions(rng, n_envs, env):
    """Unmasked random joint actions of ``n_envs`` sub-environments (illegal moves happen)."""
    moves = rng.integers(0, 5, size=(n_envs, env.n_uavs))
    clusters = rng.integers(0, env.n_clusters, size=(n_envs, env.n_uavs))
    return np.stack([moves, clusters], axis=2).reshape(n_envs, -1)


@pytest.mark.parametrize(
    "kwargs", CONFIG_KW[:3] + CONFIG_KW[4:], ids=CONFIG_IDS[:3] + CONFIG_IDS[4:]
)
def test_vector_env_matches_sync_vector_env_with_next_step_autoreset(kwargs):
    n = 3
    native = gymnasium.make_vec(ENV_ID, num_envs=n, **kwargs)
    assert isinstance(native, UAVSwarmVectorEnv)
    assert native.metadata["autoreset_mode"] is gymnasium.vector.AutoresetMode.NEXT_STEP
    sync = gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", **kwargs)
    assert native.single_observation_space == sync.single_observation_space
    assert native.single_action_space == sync.single_action_space
    assert native.observation_space == sync.observation_space
    assert native.action_space == sync.action_space

    def same(a, b):  # integers and flags exactly; costs to rounding (batched matmul order)
        assert a.keys() == b.keys()
        for k in a:
            assert np.asarray(a[k]).dtype.kind == np.asarray(b[k]).dtype.kind, k
            np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=0, err_msg=k)

    obs_n, info_n = native.reset(seed=0)
    obs_s, info_s = sync.reset(seed=0)
    same(obs_n, obs_s)
    same(info_n, info_s)
    assert obs_n in native.observation_space
    rng = np.random.default_rng(0)
    horizon = native.horizon
    restarts = 0
    for t in range(2 * horizon + 3):  # through two ends and the restarts after them
        actions = _random_joint_actions(rng, n, native)
        out_n = native.step(actions)
        out_s = sync.step(actions)
        same(out_n[0], out_s[0])
        same(out_n[4], out_s[4])
        np.testing.assert_allclose(out_n[1], out_s[1], rtol=1e-12, atol=0)
        np.testing.assert_array_equal(out_n[2], out_s[2])
        np.testing.assert_array_equal(out_n[3], out_s[3])
        # next-step convention: the frame after the truncation restarts with reward 0
        if t % (horizon + 1) == horizon:
            restarts += 1
            assert not out_n[3].any() and np.all(out_n[1] == 0.0)
            assert np.all(out_n[4]["frame"] == 0)
        assert out_n[3].all() == (t % (horizon + 1) == horizon - 1)
    assert restarts == 2
    native.close()
    sync.close()


def test_vector_env_disabled_autoreset_and_reset_mask():
    env = UAVSwarmVectorEnv(2, scenario="tiny", autoreset_mode="disabled")
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros((2, 2), dtype=np.int64))
    env.reset(seed=0)
    hover = np.tile(_joint([[HOVER, 0]]), (2, 1))
    for _ in range(env.horizon):
        _, _, _, truncated, _ = env.step(hover)
    assert truncated.all()
    with pytest.raises(gymnasium.error.ResetNeeded, match="reset_mask"):
        env.step(hover)
    obs, info = env.reset(options={"reset_mask": np.array([True, False])})
    assert info["frame"].tolist() == [0, env.horizon]
    assert obs["aoi"][0].tolist() == [env.instance.scenario.a_init] * env.n_clusters
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(hover)  # row 1 has still not been reset
    env.reset(options={"reset_mask": np.array([False, True])})
    _, _, _, truncated, info = env.step(hover)
    assert info["frame"].tolist() == [1, 1] and not truncated.any()
    np.testing.assert_array_equal(env.action_masks()[:, :5], env.sim.legal_moves(env.state)[:, 0])


def test_vector_env_bad_arguments():
    with pytest.raises(EnvArgumentError, match="num_envs"):
        UAVSwarmVectorEnv(0, scenario="tiny")
    with pytest.raises(EnvArgumentError, match="autoreset_mode"):
        UAVSwarmVectorEnv(2, scenario="tiny", autoreset_mode="same_step")
    env = UAVSwarmVectorEnv(2, scenario="tiny")
    env.reset()
    with pytest.raises(EnvArgumentError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(EnvArgumentError, match="action"):
        env.step(np.zeros((2, 3), dtype=np.int64))


# ---------------------------------------------------------------------- adapter
def _oldest_cluster_fn(n_uavs, n_clusters):
    """A deterministic joint-view callable: the first legal non-hover move, oldest clusters."""

    def act(obs):
        b = obs["aoi"].shape[0]
        moves = _move_mask({"action_mask": obs["action_mask"]}, n_clusters)  # (B U, 5)
        moves = moves.reshape(b, n_uavs, 5)[..., :4].argmax(axis=2)  # N before S before ...
        oldest = np.argsort(-obs["aoi"], axis=1, kind="stable")[:, :n_uavs]
        return np.stack([moves, oldest % n_clusters], axis=2).reshape(b, -1)

    return act


def test_observation_policy_sees_what_the_env_shows():
    env = UAVSwarmEnv(scenario="small", uavs=3, instance_seed=2)
    fn = _oldest_cluster_fn(env.n_uavs, env.n_clusters)
    obs, _ = env.reset(seed=0)
    total = 0.0
    for _ in range(env.horizon):
        action = fn({k: v[None] for k, v in obs.items()})[0]
        obs, reward, _, _, _ = env.step(action)
        total += reward
    policy = ObservationPolicy(fn, observation_space=env.observation_space, name="oldest")
    score = evaluate_policy(policy, env.instance, episodes=4, batch_size=2)
    np.testing.assert_allclose(score.objectives, -total / env.horizon, rtol=1e-12)
    check_policy(policy, env.instance)  # legal moves only, deterministic


def test_observation_policy_agent_view_matches_parallel_env():
    env = parallel_env(scenario="small", uavs=3, instance_seed=1)
    C = env.n_clusters

    def fn(obs):  # agent u: its first legal move, cluster (u + oldest) mod C
        legal = obs["action_mask"].reshape(-1, 5, C)[:, :, 0]
        move = legal.argmax(axis=1)
        agent = obs["agent"].argmax(axis=1)
        cluster = (agent + obs["aoi"].argmax(axis=1)) % C
        return move * C + cluster

    obs, _ = env.reset(seed=0)
    cost = 0.0
    while env.agents:
        batch = {k: np.stack([obs[a][k] for a in env.agents]) for k in obs["uav_0"]}
        acts = dict(zip(env.agents, fn(batch).tolist(), strict=True))
        obs, _, _, _, infos = env.step(acts)
        cost += infos["uav_0"]["cost"]
    space = env.observation_space("uav_0")
    policy = ObservationPolicy(fn, view="agent", observation_space=space)
    score = evaluate_policy(policy, env.instance, episodes=2)
    np.testing.assert_allclose(score.objectives, cost / env.horizon, rtol=1e-12)


def test_observation_policy_refuses_other_instance_and_bad_arguments():
    env = UAVSwarmEnv(scenario="small")
    policy = ObservationPolicy(lambda o: None, observation_space=env.observation_space)
    other = make_instance(Scenario.preset("small", uavs=3), seed=0)
    with pytest.raises(EnvArgumentError, match="observation_space"):
        evaluate_policy(policy, other, episodes=1)
    with pytest.raises(EnvArgumentError, match="view"):
        ObservationPolicy(lambda o: None, view="central")
    with pytest.raises(EnvArgumentError, match="act_fn"):
        ObservationPolicy("ppo")
    wrong = ObservationPolicy(lambda o: np.zeros((o["aoi"].shape[0], 3), dtype=int))
    with pytest.raises(EnvArgumentError, match="action"):
        evaluate_policy(wrong, env.instance, episodes=1)
