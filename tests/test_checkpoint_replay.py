"""studies.checkpoint_replay: a replay with nothing changed continues the run exactly; changed
settings take effect; settings that cannot change and bad input are refused in one line."""

from __future__ import annotations

import csv
import math

import pytest
import rl_setup
from usage_errors import assert_usage_error

from rl.errors import RLConfigError
from rl.trainer import Trainer
from studies import checkpoint_replay
from studies.checkpoint_replay import main, replay

TOOL = "studies.checkpoint_replay"


@pytest.fixture(scope="module")
def inst():
    return rl_setup.small_instance()


@pytest.fixture(scope="module")
def checkpoint(inst, tmp_path_factory):
    """A PCo-MARL run stopped at 12 of its 24 episodes (its checkpoint.pt)."""
    out = tmp_path_factory.mktemp("run")
    run = Trainer(inst, rl_setup.train_config("pco-marl", out_dir=str(out)), rl_setup.DQN)
    run.train(progress=False, evaluate=False, stop_after=12)
    return out / "checkpoint.pt"


@pytest.fixture(scope="module")
def uninterrupted(inst):
    """The same run's rows for episodes 16, 20 and 24, played without a stop."""
    run = Trainer(inst, rl_setup.train_config("pco-marl"), rl_setup.DQN)
    rows = run.train(progress=False, evaluate=False).runs[0].rows
    return [r for r in rows if r["episodes"] > 12]


def _training_columns(rows):
    return [(r["episodes"], r["train_average_aoi"], r["loss"], r["q_mean"]) for r in rows]


def test_unchanged_replay_continues_the_run_exactly(checkpoint, uninterrupted):
    rows = replay(Trainer.resume(checkpoint, out_dir=None), 3)
    assert [r["episodes"] for r in rows] == [16, 20, 24]
    assert _training_columns(rows) == _training_columns(uninterrupted)
    assert all(math.isnan(r["greedy_average_aoi"]) for r in rows)
    # Greedy evaluations between batches draw nothing from the training streams.
    evaluated = replay(Trainer.resume(checkpoint, out_dir=None), 3, greedy_every=1)
    assert _training_columns(evaluated) == _training_columns(uninterrupted)
    assert all(r["greedy_average_aoi"] > 0 and r["greedy_objective"] > 0 for r in evaluated)


def test_a_changed_step_size_is_played(checkpoint, uninterrupted):
    trainer = Trainer.resume(checkpoint, out_dir=None)
    changed = trainer.change_settings(lr=1e-2, target_period=7)
    assert changed.lr == 1e-2 and trainer.learner.cfg.target_period == 7
    rows = replay(trainer, 3)
    assert {r["step_size"] for r in rows} == {1e-2}  # rl_setup.DQN keeps the step constant
    assert [r["loss"] for r in rows] != [r["loss"] for r in uninterrupted]


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"hidden": (8, 8)}, "hidden"),
        ({"reward_scale": 1.0}, "reward_scale"),
        ({"replay_size": 100}, "replay_size"),
        ({"lr": -1.0}, "lr"),
        ({"loss": "l1"}, "loss"),
    ],
)
def test_settings_that_cannot_change_or_are_out_of_range_are_refused(checkpoint, changes, field):
    trainer = Trainer.resume(checkpoint, out_dir=None)
    with pytest.raises(RLConfigError) as err:
        trainer.change_settings(**changes)
    assert err.value.field == field
    assert trainer.dqn.lr == rl_setup.DQN.lr  # nothing changed


def test_cli_prints_a_line_per_batch_and_writes_the_rows(checkpoint, tmp_path, capsys):
    out = tmp_path / "replay.csv"
    argv = [str(checkpoint), "--batches", "2", "--greedy-every", "2", "--csv", str(out)]
    assert main([*argv, "--set", '{"eps_end": 0.2, "eps_start": 0.2}']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("from 12 episodes") and len(lines) == 3
    assert lines[1].startswith("16 eps 0.200") and "greedy" not in lines[1]
    assert lines[2].startswith("20 eps 0.200") and "greedy AoI" in lines[2]
    with open(out) as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == checkpoint_replay.FIELDS
    assert [int(r["episodes"]) for r in rows] == [16, 20]
    assert float(rows[1]["greedy_objective"]) > 0


def test_cli_set_takes_key_value_items_and_json_objects_alike(checkpoint, tmp_path, capsys):
    """``--set eps_end=0.2 --set eps_start=0.2`` plays what the JSON object plays; a later item
    wins over an earlier one."""
    played = {}
    for name, sets in {
        "json": ['{"eps_end": 0.2, "eps_start": 0.2}'],
        "items": ["eps_end=0.2", "eps_start=0.2"],
        "mixed": ['{"eps_end": 0.5, "eps_start": 0.2}', "eps_end=0.2"],
    }.items():
        out = tmp_path / f"{name}.csv"
        argv = [str(checkpoint), "--batches", "2", "--greedy-every", "0", "--csv", str(out)]
        assert main([*argv, *(a for item in sets for a in ("--set", item))]) == 0
        first = capsys.readouterr().out.splitlines()[0]
        assert first == 'from 12 episodes; changed: {"eps_end": 0.2, "eps_start": 0.2}'
        with open(out) as fh:
            played[name] = [(r["epsilon"], r["loss"], r["q_mean"]) for r in csv.DictReader(fh)]
    assert played["items"] == played["json"] == played["mixed"]
    assert all(float(eps) == pytest.approx(0.2) for eps, _, _ in played["json"])


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["ck.pt"], "--batches"),
        (["ck.pt", "--batches", "0"], "--batches"),
        (["ck.pt", "--batches", "1", "--set", "nope"], "KEY=VALUE"),
        (["ck.pt", "--batches", "1", "--set", "=0.1"], "KEY=VALUE"),
        (["ck.pt", "--batches", "1", "--set", "{nope"], "not JSON"),
        (["ck.pt", "--batches", "1", "--set", "[1]"], "JSON object"),
        (["ck.pt", "--batches", "1", "--greedy-every", "-1"], "--greedy-every"),
    ],
)
def test_cli_usage_errors_are_one_line(argv, needle, capsys):
    assert_usage_error(main, argv, TOOL, needle, capsys)


def test_cli_refuses_a_missing_checkpoint_and_a_fixed_setting(checkpoint, tmp_path, capsys):
    capsys.readouterr()
    assert main([str(tmp_path / "none.pt"), "--batches", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{TOOL}: error:")
    assert main([str(checkpoint), "--batches", "1", "--set", '{"hidden": [8]}']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "hidden" in err[0] and "cannot change" in err[0]
