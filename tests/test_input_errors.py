"""Property tests of the CLI's error boundary: every bad input is one line on stderr and exit 2.

Hypothesis draws bad (and some good) values for every scenario field, on the command line and
in TOML files, damages instance and plan files field by field, and sets study budget fields
to values of every JSON type. Each run goes through ``aoi_opt.cli.main`` in this process; an
exception escaping it (a traceback) fails the test, and so does an exit status other than 0
or 2, or an error of more than one line.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aoi_opt import Scenario, make_instance
from aoi_opt.cli import main
from aoi_opt.plan import Plan

SETTINGS = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

#: JSON texts of the kinds of value that broke the CLI (infinite, huge, scalars for lists, ...).
BAD_TEXTS = [
    "inf", "-inf", "nan", "1e400", "-1e400", "1" + "0" * 400, "-1", "0", "2.5", "abc", '"3"',
    "true", "null", "[]", "{}", "5", "[5]", "[[1e400, 0]]", "[[0, Infinity]]", '"NSNS"',
    "[[0, 0, 0]]", "[[-1, 0]]", "[[0.5, 0]]", '[["a", "b"]]', "[1e400]", "1e-400", "",
]  # fmt: skip
FIELDS = [f.name for f in dataclasses.fields(Scenario)]

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**30), 10**30)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=2),
    max_leaves=6,
)  # fmt: skip


def run_cli(capsys, argv) -> tuple[int, str]:
    """``main(argv)``'s status and stderr, checked: 0, or 2 with exactly one error line."""
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert rc in (0, 2), (argv, rc, err)
    if rc == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("aoi-opt: error: "), (argv, err)
    assert "Traceback" not in err
    return rc, err


@pytest.fixture(scope="module")
def tiny_files(tmp_path_factory):
    """An instance file of the tiny preset and a legal plan file for it."""
    folder = tmp_path_factory.mktemp("files")
    inst = make_instance(Scenario.preset("tiny"), seed=0)
    inst.save(folder / "inst.json")
    s = inst.scenario
    plan = Plan([[4] * s.uavs] * s.horizon, [[0] * s.uavs] * s.horizon, inst.digest)
    plan.save(folder / "plan.json")
    return folder, inst.to_dict(), plan.to_dict()


@SETTINGS
@given(field=st.sampled_from(FIELDS), text=st.sampled_from(BAD_TEXTS) | st.text(max_size=8))
def test_any_scenario_flag_value_is_accepted_or_one_line(capsys, field, text):
    rc, err = run_cli(capsys, ["scenario", "--set", f"{field}={text}"])
    if rc == 2:
        assert field in err or "scenario" in err


@SETTINGS
@given(
    data=st.dictionaries(
        st.sampled_from([*FIELDS, "preset", "colour"]), json_values, min_size=0, max_size=3
    )
)
def test_any_toml_scenario_file_is_accepted_or_one_line(capsys, tmp_path, data):
    lines = []
    for key, value in data.items():
        text = json.dumps(value, allow_nan=True)
        text = text.replace("NaN", "nan").replace("Infinity", "inf")
        lines.append(f"{key} = {text}")  # JSON values mostly read as TOML; the rest is bad TOML
    path = tmp_path / "s.toml"
    path.write_text("\n".join(lines) + "\n")
    run_cli(capsys, ["scenario", "--scenario", path])


def _damage(doc: dict, path: tuple, value):
    """A deep copy of ``doc`` with the entry at ``path`` set to ``value``."""
    out = copy.deepcopy(doc)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


def _paths(doc, prefix=()):
    """Every path into ``doc`` (dict keys and the first two list entries)."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:2]):
            yield from _paths(v, (*prefix, i))


def _write(path, doc) -> None:
    path.write_text(json.dumps(doc, allow_nan=True) if not isinstance(doc, str) else doc)


@SETTINGS
@given(data=st.data())
def test_a_damaged_instance_file_is_one_line(capsys, tmp_path, tiny_files, data):
    folder, inst, _plan = tiny_files
    where = data.draw(st.sampled_from([p for p in _paths(inst) if p]))
    value = data.draw(json_values | st.sampled_from([math.inf, 1e300, 10**400, "x", [], {}]))
    damaged = _damage(inst, where, value)
    _write(tmp_path / "inst.json", damaged)
    run_cli(capsys, ["evaluate-plan", tmp_path / "inst.json", folder / "plan.json"])


@SETTINGS
@given(data=st.data())
def test_a_damaged_plan_file_is_one_line(capsys, tmp_path, tiny_files, data):
    folder, _inst, plan = tiny_files
    where = data.draw(st.sampled_from([p for p in _paths(plan) if p]))
    value = data.draw(json_values | st.sampled_from(["NSNSNS", "H", ["HH"], [["Q"]], math.inf]))
    _write(tmp_path / "plan.json", _damage(plan, where, value))
    rc, _ = run_cli(capsys, ["evaluate-plan", folder / "inst.json", tmp_path / "plan.json"])
    if where[0] in ("format", "version"):
        assert rc == 2 or value == plan[where[0]]


@pytest.mark.parametrize(
    "text",
    ["", "\n", "# only a comment\n", "not toml at all", "\x00\xff", "grid_x = \n", "[table]\n"],
)
def test_a_scenario_file_that_sets_nothing_is_refused(capsys, tmp_path, text):
    path = tmp_path / "scenario.txt"
    path.write_bytes(text.encode("latin-1"))
    rc, err = run_cli(capsys, ["scenario", "--scenario", path])
    assert rc == 2 and "scenario" in err


_BUDGET_FIELDS = [
    "seeds", "episodes", "envs", "eval_episodes", "uavs", "horizons", "instance_seeds",
    "milp_time_limit", "methods", "dqn", "crl_uavs", "preset", "nope",
]  # fmt: skip


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(field=st.sampled_from(_BUDGET_FIELDS), value=json_values)
def test_any_budget_value_is_refused_before_any_cell_in_one_line(capsys, tmp_path, field, value):
    """``--report-only`` runs no cell: status 2 either for the bad budget or for the empty folder."""
    out = tmp_path / "study"
    argv = ["study", "optimality-gap", "--quick", "--report-only", "--out", out,
            f"--budget={field}={json.dumps(value, allow_nan=True)}"]  # fmt: skip
    rc, err = run_cli(capsys, argv)
    assert rc == 2
    assert not (out / "study.json").exists()


@pytest.mark.parametrize(
    "study, budget, needle",
    [
        ("optimality-gap", "dqn=5", "budget dqn: got 5; must be a JSON object"),
        ("optimality-gap", 'dqn={"lr": -1}', "budget dqn: setting 'lr'"),
        ("optimality-gap", 'dqn={"nope": 1}', "budget dqn: setting 'nope': unknown setting"),
        ("optimality-gap", 'dqn={"hidden": [100000]}', "setting 'hidden'"),
        ("optimality-gap", "instance_seeds=[-1]", "budget instance_seeds: got -1; must be an integer >= 0"),
        ("optimality-gap", "milp_time_limit=-5", "budget milp_time_limit: got -5; must be a finite number > 0"),
        ("optimality-gap", "uavs=3", "budget uavs: got 3; must be a list"),
        ("optimality-gap", "seeds=1e400", "budget seeds: got inf"),
        ("optimality-gap", "episodes=0", "budget episodes: got 0"),
        ("optimality-gap", "seeds=1000000", "budget seeds: got 1000000; must be an integer in [1, 1000]"),
        ("fig-rate", 'mpc_options={"window": -1}', "budget mpc_options: policy 'mpc' rejects"),
        ("fig-uavs", 'mpc_options={"nope": 1}', "budget mpc_options: policy 'mpc' rejects"),
        ("fig-rate", "learner_score=last", "budget learner_score: got 'last'; allowed: 'final', 'best-evaluation'"),
        ("fig-uavs", "learner_score=best-evaluation", "budget learner_score: 'best-evaluation' needs evaluations during training; set eval_every > 0"),
    ],
)  # fmt: skip
def test_bad_budgets_name_the_field(capsys, tmp_path, study, budget, needle):
    argv = ["study", study, "--quick", "--out", tmp_path / "s", f"--budget={budget}"]
    rc, err = run_cli(capsys, argv)
    assert rc == 2 and needle in err, err
    assert not (tmp_path / "s" / "cells").exists()  # refused before any cell


def test_an_only_pattern_that_matches_no_cell_is_refused_before_any_cell(capsys, tmp_path):
    argv = ["study", "optimality-gap", "--quick", "--out", tmp_path / "s", "--only", "nope/*"]
    rc, err = run_cli(capsys, argv)
    assert rc == 2 and "--only: 'nope/*' matches no cell of this study" in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--policy", "greedy", "--policy-option", "lookahead=abc"], "lookahead"),
        (["simulate", "--policy", "greedy", "--policy-option", "lookahead=1e400"], "lookahead"),
        (["simulate", "--policy", "greedy", "--policy-option", "nope=1"], "nope"),
        (["simulate", "--policy", "mpc", "--policy-option", "window=[1]"], "window"),
        (["simulate", "--policy", "mpc", "--policy-option", "time_limit=-1"], "time_limit"),
        (["instance", "--out", ""], "--out"),
        (["study", "optimality-gap", "--out", ""], "--out"),
    ],
)
def test_bad_options_name_the_option(capsys, argv, needle):
    rc, err = run_cli(capsys, [*argv, "--scenario", "tiny"] if argv[0] == "simulate" else argv)
    assert rc == 2 and needle in err, err


def test_solve_refuses_to_write_its_plan_over_its_instance(capsys, tiny_files, tmp_path):
    folder, inst, _ = tiny_files
    path = tmp_path / "inst.json"
    _write(path, inst)
    before = path.read_bytes()
    rc, err = run_cli(capsys, ["solve", path, "--method", "greedy", "--plan-out", path])
    assert rc == 2 and "--plan-out" in err and path.read_bytes() == before


def _typed_options():
    """``(command, option, type function)`` of every option of every command with a type."""
    import argparse

    from aoi_opt.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in sub.choices.items():
        for action in command._actions:
            if callable(action.type) and action.option_strings:
                yield name, action.option_strings[-1], action.type


def _apply(kind, text) -> None:
    """``kind(text)``, allowing only what argparse turns into a usage line (exit 2)."""
    import argparse

    try:
        kind(text)
    except (argparse.ArgumentTypeError, TypeError, ValueError):
        pass


def test_every_typed_option_refuses_every_bad_text_the_way_argparse_reports():
    options = list(_typed_options())
    assert len(options) > 20  # every command's typed options, plugins included
    for _command, _option, kind in options:
        for text in BAD_TEXTS:
            _apply(kind, text)


@SETTINGS
@given(data=st.data())
def test_every_typed_option_refuses_any_text_the_way_argparse_reports(data):
    _command, option, kind = data.draw(st.sampled_from(list(_typed_options())))
    _apply(kind, data.draw(st.text(max_size=12), label=option))
