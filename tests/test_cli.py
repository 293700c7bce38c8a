"""The ``aoi-opt`` command line: outputs equal the library's, bad input is one line and exit 2."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import types

import numpy as np
import pytest

from aoi_opt import Instance, Plan, Scenario, __version__, cli, evaluate_plan, evaluate_policy
from aoi_opt.cli import (
    Command,
    add_instance_arguments,
    build_parser,
    instance_from_args,
    main,
    positive_int,
)
from aoi_opt.errors import AoiOptError
from aoi_opt.geometry import HOVER, MOVE_NAMES
from aoi_opt.instance import make_instance
from aoi_opt.registry import make_policy

TINY = Scenario.preset("tiny")


def run(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc: int, out: str, err: str, *needles: str) -> str:
    """Exit 2, exactly one stderr line 'aoi-opt: error: ...' holding every needle, no traceback."""
    assert rc == 2, (rc, out, err)
    assert "Traceback" not in out + err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("aoi-opt: error: "), lines[0]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def table_value(out: str, key: str) -> str:
    """The value column of the table row whose key is ``key``."""
    for line in out.splitlines():
        if line.startswith(key + "  "):
            return line[len(key) :].strip()
    raise AssertionError(f"no row {key!r} in:\n{out}")


@pytest.fixture
def tiny_file(tmp_path):
    inst = make_instance(Scenario.preset("tiny", uavs=2), seed=1)
    path = tmp_path / "inst.json"
    inst.save(path)
    return inst, path


# ---------------------------------------------------------------------- instance / scenario
def test_instance_writes_the_instance_of_that_seed(capsys, tmp_path):
    out_file = tmp_path / "sub" / "inst.json"
    rc, out, err = run(
        capsys, "instance", "--scenario", "tiny", "--uavs", "2", "--seed", 3, "--out", out_file
    )
    assert rc == 0 and err == ""
    loaded = Instance.load(out_file)
    expected = make_instance(Scenario.preset("tiny", uavs=2), seed=3)
    assert loaded.scenario == expected.scenario and loaded.seed == 3
    assert loaded.digest == expected.digest
    np.testing.assert_array_equal(loaded.devices, expected.devices)
    np.testing.assert_array_equal(loaded.cluster_of_device, expected.cluster_of_device)
    np.testing.assert_array_equal(loaded.start_cells, expected.start_cells)
    assert len(out.splitlines()) == 1
    for part in ("grid 3x3", "D=50", "U=2", "C=2", "D_c=25", expected.digest):
        assert part in out


def test_other_seed_other_instance(capsys, tmp_path):
    for seed in (0, 1):
        assert (
            run(
                capsys,
                "instance",
                "--scenario",
                "tiny",
                "--seed",
                seed,
                "--out",
                tmp_path / f"{seed}.json",
            )[0]
            == 0
        )
    a, b = (Instance.load(tmp_path / f"{s}.json") for s in (0, 1))
    assert a.digest != b.digest


def test_every_scenario_field_has_a_flag_routed_to_it():
    parser = build_parser("scenario")
    help_text = parser._subparsers._group_actions[0].choices["scenario"].format_help()
    for f in dataclasses.fields(Scenario):
        flag = "--" + f.name.replace("_", "-")
        assert flag in help_text
        args = parser.parse_args(["scenario", flag, "VALUE"])
        assert args.scenario_overrides == [(f.name, "VALUE")]


def test_field_flags_apply_over_the_preset(capsys):
    rc, out, _ = run(
        capsys,
        "scenario",
        "--json",
        "--uavs",
        3,
        "--no-fly",
        "[[7,7]]",
        "--duplex",
        "half",
        "--a-max",
        6,
    )
    assert rc == 0
    expected = Scenario.preset("paper", uavs=3, no_fly=[[7, 7]], duplex="half", a_max=6)
    data = json.loads(out)
    assert data.pop("cluster_size") == expected.cluster_size == 12
    assert data.pop("n_clusters") == expected.n_clusters == 25
    assert Scenario.from_dict(data) == expected


def test_set_and_flags_apply_in_command_line_order(capsys):
    def uavs(*argv):
        rc, out, _ = run(capsys, "scenario", "--json", "--scenario", "small", *argv)
        assert rc == 0
        return json.loads(out)["uavs"], json.loads(out)["a_max"]

    assert uavs("--uavs", 3, "--set", "uavs=4") == (4, 6)
    assert uavs("--set", "uavs=4", "--uavs", 3) == (3, 6)
    assert uavs("--set", "a-max=9") == (2, 9)  # dashes read as underscores


def test_scenario_output_reads_back_as_toml(capsys, tmp_path):
    argv = [
        "--scenario",
        "tiny",
        "--devices",
        4,
        "--weights",
        "[1, 2, 3, 0.5]",
        "--start",
        "random",
    ]
    rc, out, _ = run(capsys, "scenario", *argv)
    assert rc == 0
    assert "# cluster_size (D_c) = 25" in out and "# n_clusters (C) = 1" in out
    toml_file = tmp_path / "s.toml"
    toml_file.write_text(out)
    expected = Scenario.preset("tiny", devices=4, weights=[1, 2, 3, 0.5], start="random")
    assert Scenario.from_toml(toml_file) == expected
    rc, out2, _ = run(capsys, "scenario", "--json", "--scenario", toml_file)
    assert rc == 0 and json.loads(out2)["weights"] == [1.0, 2.0, 3.0, 0.5]


# ---------------------------------------------------------------------- simulate
def test_simulate_json_equals_evaluate_policy(capsys, tiny_file):
    inst, path = tiny_file
    rc, out, err = run(
        capsys, "simulate", "--instance", path, "--policy", "random-walk", "--episodes", 20,
        "--batch-size", 8, "--policy-seed", 5, "--json",
    )  # fmt: skip
    assert rc == 0 and err == ""
    got = json.loads(out)
    score = evaluate_policy(make_policy("random-walk", inst), inst, 20, batch_size=8, seed=5)
    from aoi_opt.results import RESULT_FORMAT, policy_score_fields

    assert got["format"] == RESULT_FORMAT and got["kind"] == "simulate"
    for key, value in policy_score_fields(score).items():
        assert got[key] == value, key
    assert got["instance_digest"] == inst.digest
    assert Scenario.from_dict(got["scenario"]) == inst.scenario
    # Same numbers from the scenario flags and seed instead of the file.
    rc, out, _ = run(
        capsys, "simulate", "--scenario", "tiny", "--uavs", 2, "--seed", 1, "--policy", "random-walk",
        "--episodes", 20, "--batch-size", 8, "--policy-seed", 5, "--json",
    )  # fmt: skip
    assert rc == 0 and json.loads(out) == got


def test_simulate_table(capsys):
    rc, out, err = run(
        capsys, "simulate", "--scenario", "tiny", "--policy", "round-robin", "--episodes", 4
    )
    assert rc == 0 and err == ""
    inst = make_instance(TINY, 0)
    score = evaluate_policy(make_policy("round-robin", inst), inst, 4, seed=0)
    assert table_value(out, "policy") == "round-robin"
    assert table_value(out, "episodes").startswith("4 ")
    obj, ci = table_value(out, "P1 objective").split("(")[0].split("±")
    assert float(obj) == pytest.approx(score.objective, rel=1e-5)
    assert float(ci) == pytest.approx(score.objective_ci, abs=1e-9)
    aoi = table_value(out, "average AoI").split("±")[0]
    assert float(aoi) == pytest.approx(score.average_aoi, rel=1e-5)
    assert float(table_value(out, "mean power term")) == pytest.approx(score.power_term, rel=1e-9)
    assert table_value(out, "illegal moves") == "0"


def test_simulate_one_episode_has_no_interval(capsys):
    rc, out, _ = run(
        capsys, *"simulate --scenario tiny --policy round-robin --episodes 1 --json".split()
    )
    assert rc == 0 and json.loads(out)["objective_ci95"] is None  # NaN is not JSON


def test_progress_bar_only_on_request(capsys):
    argv = "simulate --scenario tiny --policy round-robin --episodes 6 --batch-size 4".split()
    rc, out, err = run(capsys, *argv, "--progress")
    assert rc == 0 and "episodes" in err and "P1 objective" in out
    rc, _, err = run(capsys, *argv, "--no-progress")
    assert rc == 0 and err == ""
    rc, _, err = run(capsys, *argv)  # stderr is not a terminal here
    assert rc == 0 and err == ""


# ---------------------------------------------------------------------- evaluate-plan
def test_evaluate_plan_prints_the_objective(capsys, tiny_file, tmp_path):
    inst, path = tiny_file
    T, U = inst.scenario.horizon, inst.scenario.uavs
    clusters = (np.arange(T)[:, None] + np.arange(U)[None]) % inst.n_clusters
    plan = Plan(np.full((T, U), HOVER), clusters, instance_digest=inst.digest)
    plan_path = tmp_path / "plan.json"
    plan.save(plan_path)
    expected = evaluate_plan(inst, plan)
    rc, out, err = run(capsys, "evaluate-plan", path, plan_path)
    assert rc == 0 and err == ""
    assert float(table_value(out, "P1 objective")) == pytest.approx(expected.objective, rel=1e-5)
    assert float(table_value(out, "average AoI")) == pytest.approx(expected.average_aoi, rel=1e-5)
    rc, out, _ = run(capsys, "evaluate-plan", path, plan_path, "--json")
    got = json.loads(out)
    assert rc == 0 and got["objective"] == expected.objective
    assert got["mean_power_term"] == expected.mean_power_term
    assert got["aoi_terms"] == expected.aoi_terms.tolist()


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["scenario", "--set", "foo=1"], ["'foo'", "unknown field"]),
        (["simulate", "--policy", "round-robin", "--set", "foo=1"], ["'foo'"]),
        (["scenario", "--devices", "-5"], ["'devices'", "-5"]),
        (["scenario", "--rate", "1e5"], ["'rate'", "D_c"]),
        (["scenario", "--no-fly", "[[5,5]]"], ["'no_fly'", "(5, 5)"]),
        (["scenario", "--scenario", "small", "--no-fly", "[[1,0],[1,1],[1,2],[1,3],[1,4]]"], ["'no_fly'", "cuts the grid"]),
        (["scenario", "--no-fly", "[[99,0]]"], ["'no_fly'", "off the grid"]),
        (["scenario", "--uavs", "2.5"], ["'uavs'"]),
        (["scenario", "--no-fly", "[[1,"], ["'no_fly'"]),
        (["scenario", "--duplex", "quarter"], ["'duplex'", "'half'"]),
        (["scenario", "--scenario", "huge"], ["'huge'", "paper"]),
        (["scenario", "--set", "uavs"], ["--set", "FIELD=VALUE", "aoi-opt scenario --help"]),
        (["scenario", "--dev", "3"], ["--dev", "aoi-opt scenario --help"]),
        (["simulate", "--scenario", "tiny", "--policy", "no-such-policy"], ["'no-such-policy'", "random-walk"]),
        (["simulate", "--scenario", "tiny", "--policy", "round-robin", "--policy-option", "foo=1"], ["'foo'"]),
        (["simulate", "--policy", "round-robin", "--episodes", "0"], ["--episodes", "aoi-opt simulate --help"]),
        (["simulate", "--policy", "round-robin", "--batch-size", "x"], ["--batch-size", "'x'"]),
        (["simulate", "--episodes", "3"], ["--policy"]),
        (["bogus"], ["'bogus'", "simulate"]),
        ([], ["COMMAND", "aoi-opt --help"]),
    ],
)  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(capsys, argv, needles):
    assert_one_line_error(*run(capsys, *argv), *needles)


def test_bad_instance_files(capsys, tmp_path, tiny_file):
    inst, good = tiny_file
    not_json = tmp_path / "a.json"
    not_json.write_text("{oops")
    other_tag = tmp_path / "b.json"
    other_tag.write_text(json.dumps({"format": "aoi-opt/plan", "version": 1}))
    missing = tmp_path / "c.json"
    body = inst.to_dict()
    del body["devices"]
    missing.write_text(json.dumps(body))
    bad_version = tmp_path / "d.json"
    bad_version.write_text(json.dumps({**inst.to_dict(), "version": 99}))
    cases = [
        (not_json, ["a.json", "not valid JSON"]),
        (other_tag, ["b.json", "'format'", "aoi-opt/instance"]),
        (missing, ["c.json", "devices"]),
        (bad_version, ["d.json", "'version'"]),
        (tmp_path / "nowhere.json", ["nowhere.json", "cannot read"]),
    ]
    for path, needles in cases:
        argv = ["simulate", "--instance", path, "--policy", "round-robin", "--episodes", 2]
        assert_one_line_error(*run(capsys, *argv), *needles)
        plan = tmp_path / "plan.json"
        Plan(np.full((6, 2), HOVER), np.zeros((6, 2))).save(plan)
        assert_one_line_error(*run(capsys, "evaluate-plan", path, plan), *needles)
    # --instance fixes the scenario: mixing it with scenario arguments is refused.
    argv = ["simulate", "--instance", good, "--policy", "round-robin", "--seed", 2, "--uavs", 3]
    assert_one_line_error(*run(capsys, *argv), "--instance", "--seed", "field")


def test_bad_plan_files(capsys, tmp_path, tiny_file):
    inst, path = tiny_file
    T = inst.scenario.horizon
    moves = np.full((T, 2), HOVER)
    moves[:2, 1] = MOVE_NAMES.index("S")  # UAV 1 from the BS cell (1, 1): to (1, 0), then off
    illegal = tmp_path / "illegal.json"
    Plan(moves, np.zeros((T, 2)), instance_digest=inst.digest).save(illegal)
    line = assert_one_line_error(*run(capsys, "evaluate-plan", path, illegal), "frame 1", "UAV 1")
    assert "(1, 0)" in line
    bad_cluster = tmp_path / "cluster.json"
    Plan(np.full((T, 2), HOVER), np.full((T, 2), 7)).save(bad_cluster)
    assert_one_line_error(
        *run(capsys, "evaluate-plan", path, bad_cluster), "frame 0", "UAV 0", "cluster 7"
    )
    other = tmp_path / "other.json"
    Plan(np.full((T, 2), HOVER), np.zeros((T, 2)), instance_digest="0123456789abcdef").save(other)
    assert_one_line_error(
        *run(capsys, "evaluate-plan", path, other), "0123456789abcdef", inst.digest
    )
    short = tmp_path / "short.json"
    Plan(np.full((T - 1, 2), HOVER), np.zeros((T - 1, 2))).save(short)
    assert_one_line_error(*run(capsys, "evaluate-plan", path, short), f"({T - 1}, 2)")
    letters = tmp_path / "letters.json"
    letters.write_text(
        json.dumps({**Plan(moves, np.zeros((T, 2))).to_dict(), "moves": [["Q", "H"]] * T})
    )
    assert_one_line_error(*run(capsys, "evaluate-plan", path, letters), "letters.json", "'moves'")


def test_unwritable_output(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    argv = ["instance", "--scenario", "tiny", "--out", blocker / "inst.json"]
    assert_one_line_error(*run(capsys, *argv), "cannot write", "inst.json")


def test_version_and_help(capsys):
    rc, out, _ = run(capsys, "--version")
    assert rc == 0 and out.strip() == f"aoi-opt {__version__}"
    rc, out, _ = run(capsys, "--help")
    assert rc == 0
    for cmd in cli.BUILTIN_COMMANDS:
        assert cmd.name in out and cmd.help in out


# ---------------------------------------------------------------------- extension mechanism
class FakeEntryPoint:
    """Stands in for an ``importlib.metadata.EntryPoint`` of group ``aoi_opt.commands``."""

    def __init__(self, name, obj, value="plugin.module:OBJ"):
        self.name, self.value, self.obj, self.loads = name, value, obj, 0

    def load(self):
        self.loads += 1
        if isinstance(self.obj, BaseException):
            raise self.obj
        return self.obj


def _demo_arguments(parser):
    add_instance_arguments(parser)
    parser.add_argument("--k", type=positive_int, default=1)
    parser.add_argument("--fail", choices=["aoi", "interrupt"], default=None)


def _demo_run(args):
    if args.fail == "aoi":
        raise AoiOptError("demo refuses")
    if args.fail == "interrupt":
        raise KeyboardInterrupt
    print(instance_from_args(args).digest, args.k)
    return 0


DEMO = Command("ignored-name", "a demo plugin command", _demo_arguments, _demo_run)


@pytest.fixture
def plugins(monkeypatch):
    found: list[FakeEntryPoint] = []
    monkeypatch.setattr(cli, "_command_entry_points", lambda: sorted(found, key=lambda e: e.name))
    return found


def test_plugin_command_runs_with_shared_helpers(capsys, plugins):
    plugins.append(FakeEntryPoint("demo", DEMO))
    rc, out, err = run(capsys, "demo", "--scenario", "tiny", "--seed", 2, "--k", 3)
    assert rc == 0 and err == ""
    assert out.split() == [make_instance(TINY, 2).digest, "3"]
    rc, out, _ = run(capsys, "--help")
    assert rc == 0 and "demo" in out and "a demo plugin command" in out
    assert_one_line_error(*run(capsys, "demo", "--k", 0), "--k", "aoi-opt demo --help")
    assert_one_line_error(*run(capsys, "demo", "--fail", "aoi"), "demo refuses")


def test_plugin_module_object(capsys, plugins):
    module = types.ModuleType("plugin_mod", "Module-level demo.\n\nMore text.")
    module.add_arguments, module.run = _demo_arguments, _demo_run
    plugins.append(FakeEntryPoint("mod-demo", module))
    rc, out, _ = run(capsys, "--help")
    assert rc == 0 and "Module-level demo." in out
    rc, out, _ = run(capsys, "mod-demo", "--help")
    assert rc == 0 and "More text." in out
    rc, out, _ = run(capsys, "mod-demo", "--scenario", "tiny")
    assert rc == 0 and out.split()[0] == make_instance(TINY, 0).digest


def test_plugins_load_only_when_run_or_listed(capsys, plugins):
    ep = FakeEntryPoint("demo", DEMO)
    plugins.append(ep)
    assert run(capsys, "scenario", "--scenario", "tiny")[0] == 0
    assert ep.loads == 0
    assert_one_line_error(*run(capsys, "nope"), "'nope'", "'demo'")  # listed, still not loaded
    assert ep.loads == 0
    assert run(capsys, "demo", "--scenario", "tiny")[0] == 0
    assert ep.loads == 1


def test_broken_plugin_is_one_line_and_spares_the_rest(capsys, plugins):
    plugins.append(FakeEntryPoint("broken", ImportError("No module named 'torchy'")))
    plugins.append(FakeEntryPoint("hollow", object()))
    assert_one_line_error(*run(capsys, "broken", "--anything"), "'broken'", "torchy")
    assert_one_line_error(*run(capsys, "hollow"), "'hollow'", "add_arguments")
    assert run(capsys, "scenario", "--scenario", "tiny")[0] == 0
    rc, out, _ = run(capsys, "--help")
    assert rc == 0 and "broken" in out and "hollow" in out and "unavailable" in out


def test_plugin_may_not_shadow_a_builtin(capsys, plugins):
    plugins.append(FakeEntryPoint("simulate", DEMO))
    assert_one_line_error(*run(capsys, "scenario"), "'simulate'", "built in")


def test_keyboard_interrupt_exits_130(capsys, plugins):
    plugins.append(FakeEntryPoint("demo", DEMO))
    rc, out, err = run(capsys, "demo", "--scenario", "tiny", "--fail", "interrupt")
    assert rc == 130 and err.strip() == "aoi-opt: interrupted" and "Traceback" not in out + err


# ---------------------------------------------------------------------- the real console script
def test_console_script():
    exe = shutil.which("aoi-opt")
    if exe is None:
        pytest.skip("the aoi-opt console script is not installed")
    argv = [
        exe,
        "simulate",
        "--scenario",
        "tiny",
        "--policy",
        "round-robin",
        "--episodes",
        "3",
        "--json",
    ]
    ok = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    got = json.loads(ok.stdout)
    assert (
        got["policy"] == "round-robin" and got["instance_digest"] == make_instance(TINY, 0).digest
    )
    bad = subprocess.run(
        [exe, "scenario", "--devices", "-5"], capture_output=True, text=True, timeout=120
    )
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.splitlines() == [
        "aoi-opt: error: scenario field 'devices': got -5; allowed range [1, 1000000]"
    ]
