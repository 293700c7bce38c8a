"""Seeds trained together: each seed of a batch is, bit for bit, the run of that seed alone."""

from __future__ import annotations

import copy
import shutil

import numpy as np
import pytest
import rl_setup
import torch

from rl.checkpoint import CHECKPOINT_NAME, PREVIOUS_NAME, load_checkpoint
from rl.errors import CheckpointError, RLConfigError
from rl.trainer import Trainer, seed_folder

DQN = rl_setup.DQN.replace(double=True)
_cfg = rl_setup.train_config


@pytest.fixture(scope="module")
def inst():
    return rl_setup.small_instance()


def _block_equal(batch: Trainer, index: int, alone: Trainer) -> bool:
    rows = batch.learner.seed_block(index)
    for net in ("online", "target"):
        a = getattr(batch.learner, net).parameters()
        b = getattr(alone.learner, net).parameters()
        if not all(torch.equal(p[rows], q) for p, q in zip(a, b, strict=True)):
            return False
    return True


@pytest.mark.parametrize("scheme", ["co-marl", "pco-marl", "d-marl", "c-rl"])
def test_each_seed_of_a_batch_equals_that_seed_alone(scheme, inst):
    seeds = (3, 8, 5)
    batch = Trainer(inst, _cfg(scheme), DQN, seeds=seeds)
    result = batch.train(progress=False, evaluate=False)
    assert [r.seed for r in result.runs] == list(seeds)
    assert batch.learner.updates > 0
    for i, seed in enumerate(seeds):
        alone = Trainer(inst, _cfg(scheme, seed=seed), DQN)
        alone.train(progress=False, evaluate=False)
        assert _block_equal(batch, i, alone), f"seed {seed} differs from its run alone"
        assert batch.runs[i].rng.bit_generator.state == alone.rng.bit_generator.state
        rows = batch.learner.seed_block(i)
        assert torch.equal(batch.replay.obs[rows], alone.replay.obs)
        assert torch.equal(batch.replay.action[rows], alone.replay.action)
        assert torch.equal(batch.reward_mean[rows], alone.reward_mean)
    # The seeds are different runs.
    assert not torch.equal(batch.learner.online.weight0[0], batch.learner.online.weight0[-1])


def test_greedy_evaluation_of_a_seed_in_a_batch_equals_alone(inst):
    batch = Trainer(inst, _cfg("pco-marl"), DQN, seeds=(0, 1))
    batch.train(progress=False, evaluate=False)
    alone = Trainer(inst, _cfg("pco-marl", seed=1), DQN)
    alone.train(progress=False, evaluate=False)
    a, b = batch.evaluate(index=1), alone.evaluate()
    assert a.objective == b.objective and a.average_aoi == b.average_aoi


def test_batch_folders_resume_together_and_each_seed_resumes_alone(inst, tmp_path):
    out = tmp_path / "run"
    full = Trainer(inst, _cfg("co-marl"), DQN, seeds=(0, 1))
    full.train(progress=False, evaluate=False)

    first = Trainer(inst, _cfg("co-marl", out_dir=str(out), checkpoint_every=8), DQN, seeds=(0, 1))
    result = first.train(progress=False, stop_after=12)
    assert result.interrupted and result.episodes_done == 12
    for seed in (0, 1):
        folder = seed_folder(out, seed)
        ckpt = load_checkpoint(folder / CHECKPOINT_NAME)
        assert ckpt["train_config"]["seed"] == seed and ckpt["progress"]["episodes_done"] == 12
        assert load_checkpoint(folder / PREVIOUS_NAME)["progress"]["episodes_done"] == 8
        assert (folder / "config.json").exists() and (folder / "metrics.csv").exists()

    shutil.copytree(seed_folder(out, 1), tmp_path / "alone")
    resumed = Trainer.resume(out)
    assert resumed.seeds == (0, 1) and resumed.episodes_done == 12
    resumed.train(progress=False, evaluate=False)
    for i in range(2):
        assert _block_equal(resumed, i, _alone_view(full, i))
    # One seed's folder is the folder of a single run: it resumes alone, to the same networks.
    alone = Trainer.resume(tmp_path / "alone")
    assert alone.seeds == (1,) and alone.episodes_done == 12
    alone.train(progress=False, evaluate=False)
    assert _block_equal(full, 1, alone)


class _alone_view:
    """The networks of seed ``index`` of a batch, shaped like a single run's trainer."""

    def __init__(self, trainer: Trainer, index: int):
        rows = trainer.learner.seed_block(index)

        class _L:
            online = trainer.learner.online.block(rows)
            target = trainer.learner.target.block(rows)

        self.learner = _L()


def test_a_crash_between_two_seeds_writes_resumes_from_their_common_generation(inst, tmp_path):
    out = tmp_path / "run"
    full = Trainer(inst, _cfg("pco-marl"), DQN, seeds=(0, 1))
    full.train(progress=False, evaluate=False)
    first = Trainer(inst, _cfg("pco-marl", out_dir=str(out), checkpoint_every=8), DQN, seeds=(0, 1))
    first.train(progress=False, stop_after=16)
    # As if the process died after seed 0 wrote generation 16 and before seed 1 did.
    newest = seed_folder(out, 1) / CHECKPOINT_NAME
    newest.unlink()
    (seed_folder(out, 1) / PREVIOUS_NAME).rename(newest)
    resumed = Trainer.resume(out)
    assert resumed.episodes_done == 8
    resumed.train(progress=False, evaluate=False)
    for i in range(2):
        assert _block_equal(resumed, i, _alone_view(full, i))


def test_an_unreadable_newest_checkpoint_falls_back_to_the_previous_generation(inst, tmp_path):
    out = tmp_path / "run"
    Trainer(inst, _cfg("pco-marl", out_dir=str(out), checkpoint_every=8), DQN).train(
        progress=False, stop_after=16
    )
    (out / CHECKPOINT_NAME).write_bytes(b"garbage")
    with pytest.warns(UserWarning, match="unreadable"):
        resumed = Trainer.resume(out)
    assert resumed.episodes_done == 8
    (out / PREVIOUS_NAME).write_bytes(b"")
    with pytest.raises(CheckpointError, match="nothing to resume"):
        Trainer.resume(out)


def test_bad_seed_lists_are_refused(inst):
    with pytest.raises(RLConfigError, match="seeds"):
        Trainer(inst, _cfg("pco-marl"), DQN, seeds=(1, 1))
    with pytest.raises(RLConfigError, match="seeds"):
        Trainer(inst, _cfg("pco-marl"), DQN, seeds=())


def test_stacked_and_separate_seed_streams_draw_the_same_exploration():
    from rl.dqn import exploration

    legal = np.random.default_rng(0).random((6, 5, 1, 5)) < 0.5
    legal[..., 4] = True
    together = exploration(legal, 3, 0.5, [np.random.default_rng(s) for s in (1, 2)])
    for i, s in enumerate((1, 2)):
        alone = exploration(legal[3 * i : 3 * (i + 1)], 3, 0.5, np.random.default_rng(s))
        assert np.array_equal(together[0][3 * i : 3 * (i + 1)], alone[0])
        assert np.array_equal(together[1][3 * i : 3 * (i + 1)], alone[1])


@pytest.mark.parametrize(
    "damage",
    [
        lambda c: c.pop("progress"),
        lambda c: c["learner"].pop("optimizer"),
        lambda c: c["learner"].update(online={"weight0": [1, 2]}),
        lambda c: c.update(rng=7),
        lambda c: c["replay"].pop("next_obs"),
    ],
)
def test_a_checkpoint_with_a_missing_or_malformed_part_is_one_error(damage, inst, tmp_path):
    from rl.checkpoint import save_checkpoint

    out = tmp_path / "run"
    tr = Trainer(inst, _cfg("pco-marl", out_dir=str(out)), DQN)
    tr.train(progress=False, evaluate=False, stop_after=8)
    ckpt = load_checkpoint(out / CHECKPOINT_NAME)
    ckpt.pop("format"), ckpt.pop("version")
    damage(ckpt)
    save_checkpoint(tmp_path / "bad.pt", ckpt)
    with pytest.raises(CheckpointError):
        Trainer.resume(tmp_path / "bad.pt")


def test_a_resume_clears_stale_temp_files_and_torn_metric_lines(inst, tmp_path):
    out = tmp_path / "run"
    Trainer(inst, _cfg("pco-marl", out_dir=str(out)), DQN).train(
        progress=False, evaluate=False, stop_after=8
    )
    (out / ".checkpoint.pt.abc123.tmp").write_bytes(b"half a checkpoint")
    with (out / "metrics.csv").open("a") as fh:
        fh.write("9999,12")  # a line torn by a kill
    resumed = Trainer.resume(out)
    resumed.train(progress=False, evaluate=False)
    assert not list(out.glob(".*.tmp"))
    lines = (out / "metrics.csv").read_text().splitlines()
    assert [int(x.split(",")[0]) for x in lines[1:]] == [4, 8, 12, 16, 20, 24]


def test_a_replay_over_the_memory_limit_is_refused_up_front(inst, monkeypatch):
    from aoi_opt.resources import ResourceError

    monkeypatch.setenv("AOI_OPT_MEMORY_LIMIT", "1M")
    with pytest.raises(ResourceError, match="replay"):
        Trainer(inst, _cfg("pco-marl"), DQN.replace(replay_size=100_000))


def test_adam_gives_a_seed_in_a_stack_the_step_it_gets_alone():
    """The fused Adam kernel rounds its vector loop and its scalar tail differently, so one
    call over the stack would give the last elements of a seed's block (here the 60-action
    output bias: 60 is no multiple of the vector width) other bits than that seed alone."""
    from rl.dqn import DQNLearner

    def learner(seeds: int) -> DQNLearner:
        gens = [torch.Generator().manual_seed(s) for s in range(seeds)]
        return DQNLearner(3 * seeds, 7, 12, 1, DQN.replace(lr=1e-3), gens)

    alone, stack = learner(1), learner(3)
    rng = torch.Generator().manual_seed(0)
    rows = stack.seed_block(0)

    def steps(n: int) -> None:
        for _ in range(n):
            for p, q in zip(stack._params, alone._params, strict=True):
                p.grad = torch.randn(p.shape, generator=rng) * 10.0 ** torch.randint(
                    -6, 0, p.shape, generator=rng
                )
                q.grad = p.grad[rows].clone()
            stack._adam_step()
            alone._adam_step()

    steps(20)
    # Loading a state replaces Adam's moment tensors: the steps after it must use the new ones.
    learners = (stack, alone)
    saved = [copy.deepcopy(x.state_dict()) for x in learners]
    moments = [[st["exp_avg"].clone() for st in v["optimizer"]["state"].values()] for v in saved]
    steps(3)
    for x, state in zip(learners, saved, strict=True):
        x.load_state_dict(state)
    steps(10)
    for x, loaded in zip(learners, moments, strict=True):  # the loaded moments moved on
        for p, before in zip(x._params, loaded, strict=True):
            assert not torch.equal(x.optimizer.state[p]["exp_avg"], before)
    for p, q in zip(stack._params, alone._params, strict=True):
        assert torch.equal(p[rows], q)
        for moment in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(
                stack.optimizer.state[p][moment][rows], alone.optimizer.state[q][moment]
            )
