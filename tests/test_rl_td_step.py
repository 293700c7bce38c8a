"""The gradient step as one pure function: compiled equals eager, a failing compiler falls back."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from aoi_opt import Scenario, make_instance
from rl.config import DQNConfig, TrainConfig
from rl.td_step import TDStep
from rl.trainer import Trainer


def _filled_trainer(dqn: DQNConfig) -> Trainer:
    inst = make_instance(Scenario.preset("tiny", uavs=3), seed=0)
    tr = Trainer(inst, TrainConfig(scheme="co-marl", episodes=40, envs=8, compile=False), dqn)
    while len(tr.replay) < 64:
        tr.play_batch(8)
    return tr


@torch.no_grad()  # as DQNLearner.update runs it
def test_the_compiled_step_computes_what_the_eager_step_does():
    dqn = DQNConfig(hidden=(16, 8), double=True, loss="huber", learning_starts=10**9)
    tr = _filled_trainer(dqn)
    batch = tr.replay.sample(32, np.random.default_rng(0))
    offset = torch.randn(tr.learner.groups, generator=torch.Generator().manual_seed(0))
    learner, encode = tr.learner, tr.scheme.encode
    eager = TDStep(tr.dqn, learner.n_clusters, encode, compiled=False)
    compiled = TDStep(tr.dqn, learner.n_clusters, encode, compiled=True)
    expected = eager(learner.online, learner.target, batch, offset)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = compiled(learner.online, learner.target, batch, offset)
    fallbacks = [w for w in caught if "torch.compile" in str(w.message)]
    assert not fallbacks, f"compiling fell back: {fallbacks[0].message}"
    # Same matrix products; fused elementwise work and reductions may round differently.
    for e, g in zip(expected[0], got[0], strict=True):
        torch.testing.assert_close(g, e, rtol=1e-5, atol=1e-7)
    for e, g in zip(expected[1:], got[1:], strict=True):
        torch.testing.assert_close(g, e, rtol=1e-6, atol=1e-6)
    assert any(float(g.abs().max()) > 0 for g in got[0])  # a real gradient was compared


@torch.no_grad()
def test_a_compiler_failure_warns_once_and_runs_eagerly(monkeypatch):
    dqn = DQNConfig(hidden=(8,), learning_starts=10**9)
    tr = _filled_trainer(dqn)
    batch = tr.replay.sample(16, np.random.default_rng(1))

    def broken(fn, **kwargs):
        def run(*args):
            raise RuntimeError("no C compiler here")

        return run

    monkeypatch.setattr(torch, "compile", broken)
    learner = tr.learner
    step = TDStep(tr.dqn, learner.n_clusters, tr.scheme.encode, compiled=True)
    with pytest.warns(RuntimeWarning, match="no C compiler here"):
        got = step(learner.online, learner.target, batch, None)
    assert step._compiled_fn is None
    expected = step.gradients(*step.arguments(learner.online, learner.target, batch, None))
    for e, g in zip(expected[0], got[0], strict=True):
        assert torch.equal(e, g)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # eager from now on: no second warning
        step(learner.online, learner.target, batch, None)


def test_the_step_is_built_once_for_a_scheme_s_encoder():
    tr = _filled_trainer(DQNConfig(hidden=(8,), learning_starts=10**9))
    rng = np.random.default_rng(2)
    tr.learner.update(tr.replay.sample(8, rng), tr.scheme.encode)
    first = tr.learner._step
    tr.learner.update(tr.replay.sample(8, rng), tr.scheme.encode)  # a new bound-method object
    assert tr.learner._step is first
