"""``certify`` (library and CLI): the plan replays to its objective, the bound is below the
optimum, the gap is computed from the two, and bad input is one line."""

from __future__ import annotations

import json

import pytest

from aoi_opt import Instance, Plan, Scenario, evaluate_plan, make_instance
from aoi_opt.certify import certify, start_plan
from aoi_opt.cli import main
from aoi_opt.milp import solve_milp
from aoi_opt.references import relative_gap


@pytest.fixture(scope="module")
def small():
    inst = make_instance(Scenario.preset("small", horizon=8), seed=0)
    return inst, solve_milp(inst).objective


def test_certify_proves_a_small_instance_optimal(small):
    inst, opt = small
    res = certify(inst, time_limit=60)
    assert res.status == "optimal" and res.extra["bound_method"] == "milp"
    assert res.objective == pytest.approx(opt, rel=1e-9)
    assert evaluate_plan(inst, res.plan).objective == res.objective


def test_certify_without_the_full_milp_brackets_the_optimum(small):
    inst, opt = small
    res = certify(inst, time_limit=30, max_variables=0)  # the scale-free steps only
    assert res.bound <= opt + 1e-7 <= res.objective + 2e-7
    assert evaluate_plan(inst, res.plan).objective == res.objective
    assert res.gap == pytest.approx(relative_gap(res.objective, res.bound))
    methods = {step["method"] for step in res.extra["steps"]}
    assert {"greedy", "scheduling-bound", "trajectory-bound", "partition-dp", "lns"} <= methods
    assert any(m.startswith("stationary-window-bound L=") for m in methods)
    assert "milp" not in methods
    for step in res.extra["steps"]:  # every step's own claim holds too
        assert step.get("bound", -1.0) <= opt + 1e-7
        assert step.get("objective", 1e9) >= opt - 1e-9


def test_start_plan_is_the_greedy_planner(small):
    inst, _ = small
    plan, method = start_plan(inst)
    assert method == "greedy" and plan.horizon == inst.scenario.horizon


@pytest.fixture
def small_file(tmp_path, small):
    path = tmp_path / "small.json"
    small[0].save(path)
    return path


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_json_and_plan_out(capsys, tmp_path, small_file, small):
    _, opt = small
    plan_path = tmp_path / "plan.json"
    rc, out, err = run(
        capsys, "certify", small_file, "--time-limit", "60", "--json", "--plan-out", plan_path
    )
    assert rc == 0 and "bound" in err  # progress lines on stderr
    data = json.loads(out)
    assert (data["format"], data["version"], data["kind"]) == ("aoi-opt/result", 1, "certify")
    for key in ("objective", "bound", "gap", "status", "plan_method", "bound_method"):
        assert key in data
    assert data["status"] == "optimal"
    inst = Instance.load(small_file)
    plan = Plan.load(plan_path)
    assert evaluate_plan(inst, plan).objective == pytest.approx(data["objective"], rel=1e-12)
    assert data["objective"] == pytest.approx(opt)
    # A plan file goes back in as the start plan.
    rc, out, _ = run(
        capsys, "certify", small_file, "--time-limit", "30", "--plan-in", plan_path, "--no-progress"
    )
    assert rc == 0 and "optimal" in out


@pytest.mark.parametrize(
    "argv, field",
    [
        (["--time-limit", "0"], "--time-limit"),
        (["--time-limit", "nan"], "--time-limit"),
        (["--threads", "0"], "--threads"),
    ],
)
def test_cli_bad_input_is_one_line(capsys, small_file, argv, field):
    rc, _, err = run(capsys, "certify", small_file, *argv)
    assert rc == 2
    assert field in err and len(err.strip().splitlines()) == 1


def test_solve_max_variables(capsys, small_file):
    rc, out, err = run(capsys, "solve", small_file, "--method", "milp", "--max-variables", "10")
    assert rc == 2 and "too large" in err and "limit 10" in err
    rc, out, err = run(capsys, "solve", small_file, "--method", "greedy", "--max-variables", "10")
    assert rc == 2 and "--max-variables" in err
