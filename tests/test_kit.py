"""The optimality-check kit: the shipped suite, ``aoi-opt bench``, ``aoi_opt.testing``, the
result schema."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aoi_opt import PlanPolicy, cli, evaluate_plan
from aoi_opt.bench import bench_policy
from aoi_opt.results import FIELDS, RESULT_FORMAT, RESULT_VERSION, check_record
from aoi_opt.suite import OPTIMUM_RTOL, load_suite, prove_entry, suite_specs
from aoi_opt.testing import assert_near_optimal

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def suite():
    return load_suite("core-v1")


def _optimal_plan_factory(suite):
    plans = {e.digest: e.plan for e in suite.entries}
    return lambda instance, **_: PlanPolicy(plans[instance.digest], name="optimal-plan")


# ---------------------------------------------------------------------- the suite
def test_suite_covers_what_it_promises(suite):
    entries = suite.entries
    assert len(entries) >= 30 and len({e.id for e in entries}) == len(entries)
    assert [e.id for e in entries] == [s.id for s in suite_specs("core-v1")]
    scen = [e.instance.scenario for e in entries]
    assert {s.grid_x for s in scen} == {3, 4, 5, 6, 7}
    assert {s.uavs for s in scen} == {1, 2, 3, 4}
    assert min(s.horizon for s in scen) == 8 and max(s.horizon for s in scen) == 20
    assert any(s.a_init > 1 for s in scen) and any(s.duplex == "half" for s in scen)
    assert any(s.start == "random" for s in scen)
    weighted = [s for s in scen if s.weights is not None]
    assert weighted and all(np.ptp(s.weights) > 0 for s in weighted)
    for e in entries:
        s = e.instance.scenario
        assert e.bound <= e.optimum + 1e-9 * abs(e.optimum)
        assert (e.optimum - e.bound) <= 1e-8 * abs(e.optimum)
        if "power" in e.tags:
            assert s.cell_side == 300.0 and s.zeta == 60.0
            assert e.mean_power_term > 0.5 * e.optimum
        if e.dp_optimum is not None:
            assert e.dp_optimum == pytest.approx(e.optimum, rel=OPTIMUM_RTOL)
    assert sum(e.dp_optimum is not None for e in entries) >= 5
    assert sum("binding-amax" in e.tags for e in entries) >= 3


def test_stored_optima_are_the_plans_scores(suite):
    # load_suite(check=True) replays every plan; here the same by hand, for two entries.
    for e in suite.entries[:2]:
        assert evaluate_plan(e.instance, e.plan).objective == pytest.approx(e.optimum, rel=1e-12)


def test_quickest_optima_are_proved_again(suite):
    for e in suite.quickest(3):
        proof = prove_entry(e.instance, time_limit=60)
        assert proof["optimum"] == pytest.approx(e.optimum, rel=OPTIMUM_RTOL)
        assert (
            e.instance.digest
            == suite_specs()[[s.id for s in suite_specs()].index(e.id)].instance().digest
        )


def test_a_tampered_suite_is_refused(tmp_path, suite):
    from aoi_opt.errors import InstanceFileError
    from aoi_opt.suite import _suite_path

    data = json.loads(_suite_path("core-v1").read_text())
    data["instances"][0]["optimum"] *= 0.99
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InstanceFileError, match="not the stored optimum"):
        load_suite(path)


def test_suite_is_package_data():
    text = (ROOT / "pyproject.toml").read_text()
    assert 'aoi_opt = ["data/suites/*.json"]' in text
    from importlib import resources

    assert resources.files("aoi_opt").joinpath("data/suites/core-v1.json").is_file()


# ---------------------------------------------------------------------- bench and the check
def test_optimal_plans_bench_at_zero_gap_and_pass(suite):
    res = assert_near_optimal(
        _optimal_plan_factory(suite), suite=suite, mean=1e-9, worst=1e-9, episodes=1
    )
    assert len(res.rows) == len(suite.entries)
    assert max(abs(r.gap) for r in res.rows) < 1e-9


def test_random_walk_fails_a_five_percent_bound(suite):
    with pytest.raises(AssertionError) as info:
        assert_near_optimal("random-walk", suite=suite, mean=0.05, worst=0.05, episodes=4)
    message = str(info.value)
    assert "random-walk is not near-optimal" in message and "worst instances" in message
    res = bench_policy("random-walk", suite, episodes=4)
    for r in res.worst_rows(5):
        assert r.id in message
    assert all(r.gap > 0 for r in res.rows)  # every episode's P1 is above the proven optimum


def test_greedy_is_never_below_the_optimum(suite):
    res = bench_policy("greedy", suite, episodes=1)
    assert all(r.gap >= -1e-9 for r in res.rows) and res.mean_gap > 0
    record = res.to_record()
    check_record(record)
    assert record["summary"]["worst_id"] == res.worst.id


def test_bench_takes_a_policy_object_and_a_class(suite):
    from baselines.random_walk import RandomWalk

    ids = ["g3-u1-t8", "g4-u1-t10"]
    by_object = bench_policy(RandomWalk(), suite, episodes=3, ids=ids)
    by_class = bench_policy(RandomWalk, suite, episodes=3, ids=ids)
    by_name = bench_policy("random-walk", suite, episodes=3, ids=ids)
    assert by_object.gaps.tolist() == by_class.gaps.tolist() == by_name.gaps.tolist()
    assert by_object.policy == "random-walk"


def test_fixture_from_the_plugin(near_optimal, suite):
    near_optimal(_optimal_plan_factory(suite), suite=suite, mean=1e-9, episodes=1, ids=["g3-u1-t8"])


def run(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_bench_cli_json_and_text(capsys):
    rc, out, err = run(
        capsys,
        "bench",
        "--policy",
        "round-robin",
        "--id",
        "g3-u1-t8",
        "--id",
        "g4-u1-t10",
        "--episodes",
        1,
        "--json",
    )
    assert rc == 0, err
    got = json.loads(out)
    assert (
        got["format"] == RESULT_FORMAT
        and got["version"] == RESULT_VERSION
        and got["kind"] == "bench"
    )
    check_record(got)
    assert [r["id"] for r in got["instances"]] == ["g3-u1-t8", "g4-u1-t10"]
    for r in got["instances"]:
        assert set(r) <= set(FIELDS)
        assert r["gap"] == pytest.approx((r["objective"] - r["optimum"]) / r["optimum"], rel=1e-12)
    rc, out, _ = run(
        capsys, "bench", "--policy", "round-robin", "--id", "g3-u1-t8", "--episodes", 1
    )
    assert rc == 0 and "mean gap" in out and "g3-u1-t8" in out


def test_bench_cli_module_factory_and_refusals(capsys):
    rc, out, err = run(
        capsys,
        "bench",
        "--policy",
        "baselines.greedy:GreedyPlanner",
        "--id",
        "g3-u1-t8",
        "--episodes",
        1,
        "--json",
    )
    assert rc == 0, err and json.loads(out)["policy"] == "baselines.greedy:GreedyPlanner"
    for argv, needle in (
        (["--policy", "nope"], "unknown policy"),
        (["--policy", "no_such_module:f"], "cannot import"),
        (["--policy", "greedy", "--suite", "nope"], "--suite"),
        (["--policy", "greedy", "--id", "nope"], "no instance 'nope'"),
        (["--policy", "greedy", "--option", "bogus=1"], "rejects its option(s)"),
    ):
        rc, out, err = run(capsys, "bench", *argv, "--episodes", 1)
        assert rc == 2 and out == "" and needle in err and len(err.strip().splitlines()) == 1, err


def test_suite_cli_lists_and_exports(capsys, tmp_path):
    rc, out, _ = run(capsys, "suite", "--json")
    assert rc == 0 and len(json.loads(out)["instances"]) >= 30
    rc, out, _ = run(capsys, "suite", "--export", tmp_path)
    assert rc == 0
    rc, out, err = run(
        capsys,
        "evaluate-plan",
        tmp_path / "g3-u1-t8.instance.json",
        tmp_path / "g3-u1-t8.plan.json",
        "--json",
    )
    assert rc == 0, err
    got = json.loads(out)
    check_record(got)
    assert got["kind"] == "evaluate-plan"
    assert got["objective"] == pytest.approx(load_suite()["g3-u1-t8"].optimum, rel=1e-12)
    rc, out, err = run(
        capsys, "solve", tmp_path / "g3-u1-t8.instance.json", "--method", "round-robin", "--json"
    )
    assert rc == 0, err
    got = json.loads(out)
    check_record(got)
    assert got["kind"] == "solve" and got["method"] == "round-robin" and got["plan"] is not None


def test_docs_example_runs_under_plain_pytest(tmp_path):
    example = tmp_path / "test_example.py"
    shutil.copy(ROOT / "docs" / "test_near_optimal_example.py", example)
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(example)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "2 passed" in proc.stdout


def test_bench_a_learned_checkpoint_scores_its_own_instance(capsys, tmp_path):
    suite = load_suite()
    suite["g3-u1-t8"].instance.save(tmp_path / "inst.json")
    argv = [
        "train", "--scheme", "pco-marl", "--instance", tmp_path / "inst.json", "--episodes", 8,
        "--envs", 4, "--eval-episodes", 2, "--hidden", 8, "--learning-starts", 16,
        "--batch-size", 8, "--replay-size", 100, "--no-progress", "--out", tmp_path / "run",
    ]  # fmt: skip
    assert run(capsys, *argv)[0] == 0
    ckpt = tmp_path / "run" / "checkpoint.pt"
    res = bench_policy("pco-marl", suite, episodes=2, options={"checkpoint": str(ckpt)})
    assert [r.id for r in res.rows] == ["g3-u1-t8"] and res.rows[0].gap >= -1e-9
    assert len(res.skipped) == len(suite.entries) - 1
    assert all("trained on instance" in why for _, why in res.skipped)
    with pytest.raises(AssertionError, match="not scored"):
        assert_near_optimal(
            "pco-marl", suite, mean=10.0, episodes=2, options={"checkpoint": str(ckpt)}
        )
