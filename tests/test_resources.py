"""Resource guards: sizes the validator allows but memory does not are refused up front, in one
line naming the estimate, within seconds; sizes that can be made to scale finish.

The memory limit is pinned with ``AOI_OPT_MEMORY_LIMIT`` so that the refusals do not depend on
the memory of the machine running the tests.
"""

from __future__ import annotations

import pytest

from aoi_opt import Scenario, evaluate_policy, make_instance
from aoi_opt.cli import main
from aoi_opt.errors import AoiOptError
from aoi_opt.registry import make_policy
from aoi_opt.resources import MEMORY_ENV, ResourceError, format_bytes, memory_limit


@pytest.fixture
def one_gib(monkeypatch):
    monkeypatch.setenv(MEMORY_ENV, "1G")


def _refused(capsys, argv) -> str:
    capsys.readouterr()
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["instance", "--devices", 10**6, "--out", "never.json"], "1000000 devices"),
        (["simulate", "--policy", "random-walk", "--grid-x", 1000, "--grid-y", 1000,
          "--no-fly", "[]"], "1000 x 1000 cells"),
        (["simulate", "--policy", "random-walk", "--scenario", "tiny", "--episodes", 10**9],
         "scoring 1000000000 episodes"),
        (["simulate", "--policy", "random-walk", "--scenario", "tiny", "--episodes", 10**8,
          "--batch-size", 10**8], "in batches of 100000000"),
    ],
)  # fmt: skip
def test_guarded_sizes_are_refused_with_the_estimate(capsys, tmp_path, one_gib, argv, needle):
    err = _refused(capsys, [tmp_path / a if a == "never.json" else a for a in argv])
    assert needle in err and "would need about" in err and "limit of 1 GiB" in err
    assert not (tmp_path / "never.json").exists()


def test_the_estimate_is_not_a_refusal_of_ordinary_sizes(one_gib):
    inst = make_instance(Scenario(), seed=0)  # the paper's: far below 1 GiB
    score = evaluate_policy(make_policy("random-walk", inst), inst, episodes=3)
    assert score.episodes == 3


def test_the_limit_is_read_from_the_environment(monkeypatch):
    monkeypatch.setenv(MEMORY_ENV, "512M")
    assert memory_limit() == 512 << 20 and format_bytes(512 << 20) == "512 MiB"
    monkeypatch.setenv(MEMORY_ENV, "lots")
    with pytest.raises(AoiOptError, match=MEMORY_ENV):
        memory_limit()
    monkeypatch.delenv(MEMORY_ENV)
    assert memory_limit() > 0


def test_a_million_devices_is_refused_even_at_the_default_limit(monkeypatch):
    monkeypatch.delenv(MEMORY_ENV, raising=False)
    with pytest.raises(ResourceError, match="TiB"):  # a D x D assignment of 10^6: 7 TiB
        make_instance(Scenario(devices=10**6), seed=0)


def test_greedy_lookahead_past_the_horizon_costs_nothing(tiny_instance):
    """The look-ahead table stops at the horizon, so a huge look-ahead finishes at once."""
    far = make_policy("greedy", tiny_instance, lookahead=10**12)
    near = make_policy("greedy", tiny_instance, lookahead=tiny_instance.scenario.horizon)
    assert far.table.shape == near.table.shape
    a = evaluate_policy(far, tiny_instance, episodes=2)
    b = evaluate_policy(near, tiny_instance, episodes=2)
    assert a.objective == b.objective


@pytest.mark.parametrize(
    "flag, value, field",
    [
        ("--replay-size", 10**8, "replay_size"),
        ("--hidden", 10**5, "hidden"),
        ("--envs", 10**9, "envs"),
        ("--max-joint-actions", 10**9, "max_joint_actions"),
        ("--batch-size", 10**9, "batch_size"),
    ],
)
def test_learner_sizes_are_bounded(capsys, tmp_path, flag, value, field):
    err = _refused(capsys, ["train", "--scheme", "c-rl", "--scenario", "tiny",
                            "--out", tmp_path / "run", flag, value])  # fmt: skip
    assert f"setting '{field}'" in err
    assert not (tmp_path / "run").exists()


def test_more_workers_than_memory_holds_are_refused(tmp_path, one_gib):
    from studies.cells import Cell
    from studies.runner import LocalExecutor, run_cells

    cells = [Cell.make("s", f"c/{i}", "policy", i=i) for i in range(8)]
    with pytest.raises(ResourceError, match="8 worker processes.*lower --jobs"):
        run_cells(cells, tmp_path, LocalExecutor(jobs=64), progress=False, log=lambda s: None)
    assert not list((tmp_path / "cells").glob("*.json"))
