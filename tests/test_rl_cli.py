"""``aoi-opt train`` / ``aoi-opt evaluate`` through their parser functions."""

from __future__ import annotations

import argparse
import json

import pytest
import torch

from aoi_opt.errors import AoiOptError
from rl.checkpoint import load_checkpoint
from rl.cli import EVALUATE, TRAIN, _flushes_denormals, add_evaluate_parser, add_train_parser


def _parser():
    parser = argparse.ArgumentParser(prog="aoi-opt")
    sub = parser.add_subparsers(dest="command", required=True)
    add_train_parser(sub)
    add_evaluate_parser(sub)
    return parser


def _run(argv):
    args = _parser().parse_args(argv)
    return args._run(args)


TRAIN_ARGS = [
    "train",
    "--scheme",
    "pco-marl",
    "--scenario",
    "small",
    "--uavs",
    "2",
    "--horizon",
    "6",
    "--episodes",
    "16",
    "--envs",
    "8",
    "--eval-episodes",
    "3",
    "--hidden",
    "16",
    "16",
    "--learning-starts",
    "40",
    "--batch-size",
    "16",
    "--replay-size",
    "300",
    "--double",
    "--updates-per-frame",
    "1/4",
    "--no-progress",
]


def test_train_evaluate_and_resume(tmp_path, capsys):
    out = tmp_path / "run"
    assert _run([*TRAIN_ARGS, "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes_done"] == 16 and summary["final_eval"]["illegal_moves"] == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["dqn_config"]["double"] is True and cfg["dqn_config"]["hidden"] == [16, 16]
    assert cfg["dqn_config"]["updates_per_frame"] == 0.25
    assert cfg["scenario"]["uavs"] == 2 and cfg["scenario"]["horizon"] == 6

    # A second train into the same folder must say --resume; --resume raises the budget.
    with pytest.raises(AoiOptError, match="--resume"):
        _run([*TRAIN_ARGS, "--out", str(out)])
    assert _run(["train", "--resume", "--out", str(out), "--episodes", "24", "--no-progress"]) == 0
    assert "24/24 episodes" in capsys.readouterr().out
    with pytest.raises(AoiOptError, match="learner settings"):
        _run(["train", "--resume", "--out", str(out), "--lr", "0.1", "--no-progress"])
    with pytest.raises(AoiOptError, match="instance"):
        _run(["train", "--resume", "--out", str(out), "--uavs", "3", "--no-progress"])

    ckpt = str(out / "checkpoint.pt")
    assert (
        _run(
            [
                "evaluate",
                "--checkpoint",
                ckpt,
                "--episodes",
                "4",
                "--compare",
                "round-robin",
                "--json",
            ]
        )
        == 0
    )
    rows = json.loads(capsys.readouterr().out)
    assert [r["policy"] for r in rows] == ["pco-marl", "round-robin"]
    from aoi_opt.results import RESULT_FORMAT, check_record

    for r in rows:  # the shared result schema: tagged, and field names from one table
        check_record(r)
        assert r["format"] == RESULT_FORMAT and r["kind"] == "evaluate" and "mean_power_term" in r
    assert _run(["evaluate", "--checkpoint", str(out / "policy.pt"), "--episodes", "4"]) == 0
    table = capsys.readouterr().out
    assert "pco-marl" in table and "P1 objective" in table


def test_train_without_flushing_denormals_and_the_flag_restored(tmp_path, capsys):
    from rl.denormals import flushing_denormals

    before = flushing_denormals()
    out = tmp_path / "run"
    assert _run([*TRAIN_ARGS, "--out", str(out), "--no-flush-denormals", "--json"]) == 0
    assert json.loads((out / "config.json").read_text())["train_config"]["flush_denormals"] is False
    assert flushing_denormals() is before
    # A resume keeps the run's setting from its very start (torch's worker threads included),
    # unless the command line names one.
    resume = ["train", "--resume", "--out", str(out), "--episodes", "48"]
    assert _flushes_denormals(_parser().parse_args(resume)) is False
    assert _flushes_denormals(_parser().parse_args([*resume, "--flush-denormals"])) is True
    assert _run([*TRAIN_ARGS, "--out", str(tmp_path / "on"), "--json"]) == 0
    assert json.loads((tmp_path / "on" / "config.json").read_text())["train_config"][
        "flush_denormals"
    ]
    assert flushing_denormals() is before


def test_train_on_the_torch_simulator_gives_the_numpy_simulators_run(tmp_path, capsys):
    runs = {}
    for simulator in ("numpy", "torch"):
        out = tmp_path / simulator
        assert _run([*TRAIN_ARGS, "--out", str(out), "--simulator", simulator, "--json"]) == 0
        capsys.readouterr()
        assert (
            json.loads((out / "config.json").read_text())["train_config"]["simulator"] == simulator
        )
        runs[simulator] = load_checkpoint(out / "policy.pt", with_replay=False)["learner"]["online"]
    assert all(torch.equal(runs["numpy"][k], runs["torch"][k]) for k in runs["numpy"])
    with pytest.raises(SystemExit) as err:
        _run([*TRAIN_ARGS, "--out", str(tmp_path / "x"), "--simulator", "jax"])
    assert err.value.code == 2


def test_train_needs_a_scheme_and_commands_are_exported():
    with pytest.raises(AoiOptError, match="--scheme"):
        _run(["train", "--scenario", "tiny", "--no-progress"])
    assert TRAIN.name == "train" and EVALUATE.name == "evaluate"
    assert callable(TRAIN.add_arguments) and callable(EVALUATE.run)


def test_train_and_evaluate_through_the_aoi_opt_command(tmp_path, capsys):
    from aoi_opt.cli import main

    out = tmp_path / "run"
    argv = ["train", "--scheme", "d-marl", "--scenario", "tiny", "--episodes", "8", "--envs", "4"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    assert (out / "checkpoint.pt").is_file() and (out / "metrics.csv").is_file()
    capsys.readouterr()
    rc = main(["evaluate", "--checkpoint", str(out / "policy.pt"), "--episodes", "3", "--json"])
    assert rc == 0
    assert "objective" in capsys.readouterr().out
    # Bad input through the shared CLI: one line, exit 2.
    assert main(["train", "--scheme", "d-marl", "--episodes", "-3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("aoi-opt: error:") and "episodes" in err[0]


def test_train_seeds_in_one_process_and_resume_the_batch(tmp_path, capsys):
    out = tmp_path / "batch"
    args = [*TRAIN_ARGS, "--out", str(out), "--train-seeds", "4,7", "--json"]
    assert _run(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["seeds"] == [4, 7] and [r["seed"] for r in summary["runs"]] == [4, 7]
    for run in summary["runs"]:
        assert run["final_eval"]["illegal_moves"] == 0
        cfg = json.loads((out / f"seed-{run['seed']}" / "config.json").read_text())
        assert cfg["train_config"]["seed"] == run["seed"]
    # The same seeds once more into that folder must say --resume; --resume takes the folder.
    with pytest.raises(AoiOptError, match="--resume"):
        _run(args)
    resume = ["train", "--resume", "--out", str(out), "--episodes", "24", "--no-progress"]
    assert _run([*resume, "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["episodes_done"] == 24 and again["seeds"] == [4, 7]
    # A budget below what is done is refused rather than reported as done.
    with pytest.raises(AoiOptError, match="below the 24 episodes"):
        _run(["train", "--resume", "--out", str(out), "--episodes", "8", "--no-progress"])


@pytest.mark.parametrize("seeds", ["1,1", "a,b", "-1,2"])
def test_bad_seed_lists_are_refused_by_the_parser(seeds, capsys):
    with pytest.raises(SystemExit) as exc:
        _parser().parse_args([*TRAIN_ARGS, "--train-seeds", seeds])
    assert exc.value.code == 2
    assert "--train-seeds" in capsys.readouterr().err
