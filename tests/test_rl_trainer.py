"""Training runs are reproducible: same seed same run; a resumed run equals the uninterrupted one."""

from __future__ import annotations

import csv
import json
import os
import signal

import numpy as np
import pytest
import rl_setup
import torch

from rl.checkpoint import load_checkpoint, save_checkpoint
from rl.config import (
    DEFAULT_LR_DECAY_TO,
    DQNConfig,
    TrainConfig,
    budget_defaults,
    default_replay_size,
    min_updates_per_frame,
    saved_dqn_config,
)
from rl.errors import CheckpointError, RLConfigError
from rl.trainer import METRIC_FIELDS, Trainer

DQN = rl_setup.DQN
_cfg = rl_setup.train_config


@pytest.fixture(scope="module")
def inst():
    return rl_setup.small_instance()


def _params(trainer):
    return [p.detach().clone() for p in trainer.learner.online.parameters()]


def _same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("scheme", ["co-marl", "pco-marl", "d-marl", "c-rl"])
def test_same_seed_same_run_and_resume_equals_uninterrupted(scheme, inst, tmp_path):
    full = Trainer(inst, _cfg(scheme), DQN)
    full.train(progress=False, evaluate=False)
    again = Trainer(inst, _cfg(scheme), DQN)
    again.train(progress=False, evaluate=False)
    assert full.learner.updates > 0
    assert _same(_params(full), _params(again))
    other = Trainer(inst, _cfg(scheme, seed=4), DQN)
    other.train(progress=False, evaluate=False)
    assert not _same(_params(full), _params(other))

    # Evaluations and checkpoints draw nothing from the training streams.
    out = tmp_path / scheme
    first = Trainer(inst, _cfg(scheme, out_dir=str(out), eval_every=8, checkpoint_every=8), DQN)
    result = first.train(progress=False, stop_after=12)
    assert result.interrupted and result.episodes_done == 12
    ckpt = load_checkpoint(out / "checkpoint.pt")
    assert ckpt["progress"]["episodes_done"] == 12 and ckpt["exact"]
    resumed = Trainer.resume(out / "checkpoint.pt")
    assert resumed.episodes_done == 12
    resumed.train(progress=False)
    assert resumed.frames == full.frames and resumed.learner.updates == full.learner.updates
    assert _same(_params(resumed), _params(full))
    assert all(
        torch.equal(a, b)
        for a, b in zip(
            resumed.learner.target.parameters(), full.learner.target.parameters(), strict=True
        )
    )
    assert torch.equal(resumed.replay.obs, full.replay.obs)
    assert resumed.rng.bit_generator.state == full.rng.bit_generator.state


@pytest.fixture
def default_sigint():
    """SIGINT as in an interactive run (CI may start the tests with it ignored)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def _interrupt_second_batch(monkeypatch, signum=signal.SIGINT):
    original = Trainer.play_batch
    calls = {"n": 0}

    def play_and_interrupt(self, batch):
        calls["n"] += 1
        if calls["n"] == 2:
            os.kill(os.getpid(), signum)  # Ctrl-C (or SIGTERM) in the middle of the second batch
        return original(self, batch)

    monkeypatch.setattr(Trainer, "play_batch", play_and_interrupt)
    return lambda: monkeypatch.setattr(Trainer, "play_batch", original)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["Ctrl-C", "SIGTERM"])
def test_ctrl_c_finishes_the_batch_writes_a_checkpoint_and_resumes_exactly(
    inst, tmp_path, monkeypatch, default_sigint, signum
):
    full = Trainer(inst, _cfg("co-marl"), DQN)
    full.train(progress=False, evaluate=False)
    out = tmp_path / "run"
    tr = Trainer(inst, _cfg("co-marl", out_dir=str(out)), DQN)
    term_before = signal.getsignal(signal.SIGTERM)
    restore = _interrupt_second_batch(monkeypatch, signum)
    result = tr.train(progress=False, evaluate=False)
    restore()
    assert result.interrupted and result.episodes_done == 8
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored
    assert signal.getsignal(signal.SIGTERM) is term_before
    resumed = Trainer.resume(out / "checkpoint.pt")
    resumed.train(progress=False, evaluate=False)
    assert _same(_params(resumed), _params(full))
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert [int(r["episodes"]) for r in rows] == [4, 8, 12, 16, 20, 24]


def test_exact_only_resumes_from_the_last_batch_boundary_not_a_hard_stop(
    inst, tmp_path, monkeypatch, default_sigint
):
    full = Trainer(inst, _cfg("co-marl"), DQN)
    full.train(progress=False, evaluate=False)
    out = tmp_path / "run"
    tr = Trainer(inst, _cfg("co-marl", out_dir=str(out), checkpoint_every=8), DQN)
    original = Trainer.play_batch
    calls = {"n": 0}

    def hard_stop_in_fourth_batch(self, batch):
        calls["n"] += 1
        if calls["n"] == 4:  # two Ctrl-C: stop at once, mid-batch
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
        return original(self, batch)

    monkeypatch.setattr(Trainer, "play_batch", hard_stop_in_fourth_batch)
    assert tr.train(progress=False, evaluate=False).interrupted
    monkeypatch.setattr(Trainer, "play_batch", original)
    assert not load_checkpoint(out / "checkpoint.pt")["exact"]
    with pytest.warns(UserWarning, match="middle of a batch"):
        Trainer.resume(out)  # by default the newest, with a warning
    with pytest.warns(UserWarning, match="not exact"):
        resumed = Trainer.resume(out, exact_only=True)
    assert resumed.episodes_done == 8  # the periodic checkpoint before the hard stop
    resumed.train(progress=False, evaluate=False)
    assert _same(_params(resumed), _params(full))


def test_a_run_started_with_sigint_ignored_keeps_ignoring_it(inst, monkeypatch):
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as under nohup
    try:
        restore = _interrupt_second_batch(monkeypatch)
        result = Trainer(inst, _cfg("co-marl"), DQN).train(progress=False, evaluate=False)
        restore()
        assert not result.interrupted and result.episodes_done == 24
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        # SIGTERM still stops it after the batch: the way to stop a background run.
        restore = _interrupt_second_batch(monkeypatch, signal.SIGTERM)
        result = Trainer(inst, _cfg("co-marl"), DQN).train(progress=False, evaluate=False)
        restore()
        assert result.interrupted and result.episodes_done == 8
    finally:
        signal.signal(signal.SIGINT, before)


def test_run_folder_holds_config_metrics_and_policy(inst, tmp_path):
    out = tmp_path / "run"
    tr = Trainer(inst, _cfg("d-marl", out_dir=str(out), eval_every=12), DQN)
    result = tr.train(progress=False)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["scheme"] == "d-marl" and cfg["instance_digest"] == inst.digest
    assert DQNConfig.from_dict(cfg["dqn_config"]) == DQN
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert list(rows[0]) == list(METRIC_FIELDS) and len(rows) == 6
    evals = [r for r in rows if r["eval_objective"]]
    assert [int(r["episodes"]) for r in evals] == [12, 24]
    assert float(evals[-1]["eval_objective"]) == pytest.approx(result.final_eval.objective)
    policy_file = load_checkpoint(out / "policy.pt")
    assert policy_file["replay"] is None
    best = load_checkpoint(out / "best.pt")
    best_eval = min(float(r["eval_objective"]) for r in evals)
    assert best["progress"]["best_objective"] == pytest.approx(best_eval)
    assert tr.runs[0].best_objective == pytest.approx(best_eval)
    with pytest.raises(CheckpointError):
        Trainer.resume(out / "policy.pt")
    assert result.frames_per_s > 0 and np.isfinite(float(rows[-1]["loss"]))


def test_bad_checkpoints_and_settings_are_refused(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        load_checkpoint(bad)
    save_checkpoint(tmp_path / "v.pt", {"scheme": "x"})
    with pytest.raises(CheckpointError, match="missing"):
        load_checkpoint(tmp_path / "v.pt")
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "absent.pt")
    with pytest.raises(RLConfigError, match="gamma"):
        DQNConfig(gamma=1.0)
    with pytest.raises(RLConfigError, match="scheme"):
        TrainConfig(scheme="dqn")
    with pytest.raises(RLConfigError, match="nope"):
        DQNConfig.from_dict({"nope": 1})


def test_steps_per_frame_grow_with_the_cluster_count_above_25():
    # 1/16 up to 25 clusters (every paper-scenario setting unchanged), then (C / 25)^2 times more.
    assert [min_updates_per_frame(c) for c in (1, 12, 25)] == [1 / 16] * 3
    assert min_updates_per_frame(50) == 1 / 4
    assert min_updates_per_frame(30) == pytest.approx(0.09)
    assert min_updates_per_frame(38) == pytest.approx(0.1444)
    assert min_updates_per_frame(1_000) == 1.0
    with pytest.raises(RLConfigError, match="clusters"):
        min_updates_per_frame(0)
    # At the paper's budget the floor is what a long run takes; a short run takes more anyway.
    many = budget_defaults(
        TrainConfig(episodes=100_000), DQNConfig(), horizon=60, clusters=50, uavs=10
    )
    assert many[1].updates_per_frame == 1 / 4
    short = budget_defaults(
        TrainConfig(episodes=400), DQNConfig(), horizon=12, clusters=50, uavs=10
    )
    assert short[1].updates_per_frame == 1.0


def test_the_replay_grows_with_the_steps_above_25_clusters():
    # 100 000 frames up to 25 clusters (every paper-scenario record keeps its key), then as the
    # floor of the steps per frame grows; the size alone sets it, not the budget.
    assert [default_replay_size(c) for c in (1, 12, 25)] == [100_000] * 3
    assert [default_replay_size(c) for c in (30, 38, 50)] == [144_000, 231_040, 400_000]
    assert default_replay_size(10**6) == 1_600_000  # steps capped at 1 per frame
    for episodes in (400, 100_000):
        _, dqn = budget_defaults(
            TrainConfig(episodes=episodes), DQNConfig(), 60, clusters=50, uavs=10
        )
        assert dqn.replay_size == 400_000
    given = budget_defaults(TrainConfig(), DQNConfig(replay_size=500), 60, clusters=50, uavs=10)[1]
    assert given.replay_size == 500
    with pytest.raises(RLConfigError, match="replay_size"):
        DQNConfig(replay_size=0)


def test_settings_left_unset_follow_the_budget_and_are_stored(inst, tmp_path):
    paper = budget_defaults(
        TrainConfig(episodes=100_000), DQNConfig(), horizon=60, clusters=12, uavs=10
    )
    assert (paper[0].envs, paper[1].updates_per_frame, paper[1].learning_starts) == (
        64,
        1 / 16,
        2_000,
    )
    assert paper[1].lr == 1e-4  # the paper's rate from 160 000 frames on
    assert paper[1].target_period == 250
    # C-RL's one learner over the joint action: a slower target in a long run only.
    crl = [
        budget_defaults(TrainConfig(scheme="c-rl", episodes=n), DQNConfig(), 60, 12, u)[1]
        for n, u in ((100_000, 2), (400, 2), (100_000, 1))
    ]
    assert [d.target_period for d in crl] == [1_000, 250, 250]  # joint actions, long runs only
    # Any learner on more than 25 clusters (5 C > 125 actions per UAV): slower in a long run too.
    many = [
        budget_defaults(TrainConfig(scheme=sc, episodes=n), DQNConfig(), 60, c, 10)[1]
        for sc, n, c in (("pco-marl", 100_000, 30), ("co-marl", 20_000, 26), ("d-marl", 400, 30))
    ]
    assert [d.target_period for d in many] == [1_000, 1_000, 250]
    # ... and PCo-MARL explores more after the decay (epsilon's floor 0.1 instead of 0.05).
    assert [d.eps_end for d in many] == [0.1, 0.05, 0.05]
    assert paper[1].eps_end == 0.05
    edge = budget_defaults(
        TrainConfig(scheme="pco-marl", episodes=100_000), DQNConfig(), 60, 25, 10
    )
    assert (edge[1].target_period, edge[1].eps_end) == (250, 0.05)
    short = budget_defaults(
        TrainConfig(episodes=400), DQNConfig(), horizon=12, clusters=12, uavs=10
    )
    assert (short[0].envs, short[1].updates_per_frame, short[1].learning_starts) == (16, 1.0, 480)
    assert short[1].lr == 1e-3
    middle = budget_defaults(
        TrainConfig(episodes=2_000), DQNConfig(), horizon=12, clusters=12, uavs=10
    )
    assert middle[1].updates_per_frame == pytest.approx(10_000 / 24_000)
    edge = budget_defaults(
        TrainConfig(episodes=16_000), DQNConfig(), horizon=10, clusters=12, uavs=10
    )  # 160 000
    below = budget_defaults(
        TrainConfig(episodes=15_999), DQNConfig(), horizon=10, clusters=12, uavs=10
    )
    assert (edge[1].lr, edge[1].updates_per_frame, below[1].lr) == (1e-4, 1 / 16, 1e-3)
    given = DQNConfig(
        updates_per_frame=0.5,
        learning_starts=7,
        lr=3e-4,
        replay_size=900,
        lr_decay_to=0.5,
        target_period=9,
        eps_end=0.2,
    )
    assert budget_defaults(
        TrainConfig(episodes=400, envs=3), given, horizon=12, clusters=12, uavs=10
    ) == (
        TrainConfig(episodes=400, envs=3),
        given,
    )
    # The trainer stores the filled-in values: a resumed run with a raised budget keeps them.
    out = tmp_path / "run"
    tr = Trainer(
        inst, _cfg("pco-marl", out_dir=str(out), envs=None), DQN.replace(learning_starts=None)
    )
    tr.train(progress=False, evaluate=False)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["dqn_config"]["learning_starts"] == 24 * 6 // 10 and cfg["train_config"]["envs"] == 1
    again = Trainer.resume(out, episodes=48)
    assert again.dqn.learning_starts == 14 and again.config.envs == 1


def test_the_step_size_decays_after_epsilon_by_default(inst, tmp_path):
    # At every cluster count the step falls linearly from where epsilon's decay ends to a tenth
    # at the last frame, unless a run asks for another fraction (1: the paper's constant step).
    for clusters in (1, 12, 25, 38, 50):
        _, dqn = budget_defaults(TrainConfig(episodes=20_000), DQNConfig(), 60, clusters, 10)
        assert dqn.lr_decay_to == DEFAULT_LR_DECAY_TO == 0.1
    _, dqn = budget_defaults(TrainConfig(episodes=20_000), DQNConfig(lr_decay_to=1.0), 60, 38, 10)
    assert dqn.lr_decay_to == 1.0
    out = tmp_path / "run"
    tr = Trainer(inst, _cfg("pco-marl", out_dir=str(out)), DQN.replace(lr_decay_to=0.1))
    total = tr.total_frames  # epsilon decays over the first half
    assert [tr.step_size(f) / 1e-4 for f in (0, total // 2, 3 * total // 4, total)] == (
        pytest.approx([1.0, 1.0, 0.55, 0.1])
    )
    tr.train(progress=False, evaluate=False)
    assert tr.learner.optimizer.param_groups[0]["lr"] == pytest.approx(1e-5)
    constant = Trainer(inst, _cfg("pco-marl"), DQN)
    assert {constant.step_size(f) for f in (0, total // 2, total)} == {1e-4}
    with pytest.raises(RLConfigError, match="lr_decay_to"):
        DQNConfig(lr_decay_to=1.5)
    # lr_decay_end ends the decay earlier: a tenth by 60% of the frames here, held after.
    early = Trainer(inst, _cfg("pco-marl"), DQN.replace(lr_decay_to=0.1, lr_decay_end=0.6))
    assert [early.step_size(x * total) / 1e-4 for x in (0.5, 0.55, 0.6)] == (
        pytest.approx([1.0, 0.55, 0.1])
    )
    assert early.step_size(total) == pytest.approx(1e-5)
    abrupt = Trainer(inst, _cfg("pco-marl"), DQN.replace(lr_decay_to=0.1, lr_decay_end=0.5))
    assert (abrupt.step_size(total // 2), abrupt.step_size(total // 2 + 1)) == (
        pytest.approx((1e-4, 1e-5))
    )
    with pytest.raises(RLConfigError, match=r"lr_decay_end.*\[eps_decay, 1\] = \[0.5, 1\]"):
        DQNConfig(lr_decay_end=0.4)
    # A run saved before the setting existed trained at a constant step, and resumes so.
    cfg = json.loads((out / "config.json").read_text())
    added = ("lr_decay_to", "lr_decay_end")
    assert saved_dqn_config({k: v for k, v in cfg["dqn_config"].items() if k not in added}) == DQN


def test_a_metrics_file_of_an_older_version_is_rewritten_with_the_current_columns(inst, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    old = [f for f in METRIC_FIELDS if f != "cpu_s"]
    (out / "metrics.csv").write_text(",".join(old) + "\n" + ",".join(["0"] * len(old)) + "\n")
    tr = Trainer(inst, _cfg("pco-marl", out_dir=str(out)), DQN)
    tr._prepare_folder(tr.runs[0])  # as train() does before its first row
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert list(rows[0]) == list(METRIC_FIELDS) and len(rows) == 1
    assert rows[0]["cpu_s"] == "" and rows[0]["episodes"] == "0"
