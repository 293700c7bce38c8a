"""``aoi-opt solve``: every method runs, results are honest, plans replay, bad input is one line."""

from __future__ import annotations

import json

import pytest

from aoi_opt import Instance, Plan, Scenario, evaluate_plan, make_instance
from aoi_opt.cli import main
from baselines.solve import METHODS, solve

TINY = Scenario.preset("tiny", uavs=2, devices=75, horizon=4)


@pytest.fixture
def tiny_file(tmp_path):
    path = tmp_path / "tiny.json"
    make_instance(TINY, seed=2).save(path)
    return path


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_every_method_orders_bound_optimum_planners(tiny_file):
    inst = Instance.load(tiny_file)
    results = {m: solve(inst, m, time_limit=20) for m in METHODS}
    optimum = results["milp"].objective
    assert results["milp"].status == "optimal"
    assert results["dp"].objective == pytest.approx(optimum, abs=1e-6)
    for m in ("lp", "bound"):
        assert results[m].plan is None and results[m].objective is None
        assert results[m].bound <= optimum + 1e-9
    for m in ("greedy", "graph", "mpc"):
        assert results[m].status == "feasible" and results[m].bound is None
        assert results[m].objective >= optimum - 1e-9
        assert evaluate_plan(inst, results[m].plan).objective == pytest.approx(results[m].objective)


def test_json_and_plan_out_replay(capsys, tmp_path, tiny_file):
    plan_path = tmp_path / "plan.json"
    rc, out, _ = run(
        capsys, "solve", tiny_file, "--method", "milp", "--json", "--plan-out", plan_path
    )
    assert rc == 0
    data = json.loads(out)
    assert data["status"] == "optimal" and data["gap"] <= 1e-9
    assert data["bound"] <= data["objective"] + 1e-9
    plan = Plan.load(plan_path)
    assert plan.meta["status"] == "optimal"
    replay = evaluate_plan(Instance.load(tiny_file), plan).objective
    assert replay == pytest.approx(data["objective"], abs=1e-6)
    rc, out, _ = run(capsys, "evaluate-plan", tiny_file, plan_path, "--json")
    assert rc == 0 and json.loads(out)["objective"] == pytest.approx(replay)


def test_table_output_names_every_field(capsys, tiny_file):
    rc, out, _ = run(capsys, "solve", tiny_file, "--method", "bound")
    assert rc == 0
    for key in ("method", "status", "objective", "bound", "gap", "time"):
        assert key in out
    assert "bound" in out.split("status")[1].splitlines()[0]


def one_line_error(rc, out, err, *needles):
    assert rc == 2 and "Traceback" not in out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("aoi-opt: error:"), err
    for n in needles:
        assert n in lines[0]


def test_too_large_for_exact_names_a_method_that_fits(capsys, tmp_path):
    path = tmp_path / "paper.json"
    make_instance(Scenario.preset("paper"), seed=0).save(path)
    one_line_error(*run(capsys, "solve", path, "--method", "milp"), "mpc")
    one_line_error(*run(capsys, "solve", path, "--method", "dp"), "milp")


def test_bad_solve_input_is_one_line(capsys, tmp_path, tiny_file):
    one_line_error(*run(capsys, "solve", tiny_file, "--method", "nope"), "method")
    one_line_error(*run(capsys, "solve", tiny_file, "--method", "milp", "--gap", "2"), "gap")
    one_line_error(
        *run(capsys, "solve", tiny_file, "--method", "milp", "--time-limit", "-1"), "time"
    )
    one_line_error(
        *run(capsys, "solve", tiny_file, "--method", "bound", "--plan-out", tmp_path / "p.json"),
        "plan",
    )
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    one_line_error(*run(capsys, "solve", bad, "--method", "bound"), "JSON")
