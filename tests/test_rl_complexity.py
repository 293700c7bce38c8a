"""Table II figures: counted multiply-adds equal the layer formula; signalling equals SPEC."""

from __future__ import annotations

import pytest

from aoi_opt import Scenario, make_instance
from rl.complexity import formula_macs, scheme_complexity, signalling
from rl.errors import RLConfigError
from rl.schemes import make_scheme


def test_signalling_gives_the_papers_table_at_three_uavs():
    assert [signalling(s, 3) for s in ("c-rl", "co-marl", "pco-marl", "d-marl", "rw")] == [
        3,
        12,
        9,
        6,
        3,
    ]
    assert signalling("co-marl", 10) == 10 * 9 + 20
    with pytest.raises(RLConfigError):
        signalling("x", 3)


@pytest.mark.parametrize("name", ["co-marl", "pco-marl", "d-marl", "c-rl"])
def test_counted_multiply_adds_equal_the_formula(name):
    inst = make_instance(Scenario.preset("small", uavs=3), seed=0)
    row = scheme_complexity(name, inst, repeats=2)
    scheme = make_scheme(name, inst)
    assert row.macs_per_decision == formula_macs(scheme) > 0
    assert row.signalling == signalling(name, 3) and row.uavs == 3
    assert 0 < row.episode_time_s < 5


def test_paper_table_two_sizes():
    inst = make_instance(Scenario.preset("paper", uavs=3), seed=0)
    c = inst.n_clusters
    one = 14 * 64 + 64 * 128 + 128 * 64 + 64 * 5 * c  # in = 2 cell + 12 ages
    assert formula_macs(make_scheme("pco-marl", inst)) == 3 * one
    co_in = 14 + 3 * (5 + c)
    assert formula_macs(make_scheme("co-marl", inst)) == 3 * (one + (co_in - 14) * 64)
    assert formula_macs(make_scheme("c-rl", inst)) == 18 * 64 + 2 * 64 * 128 + 64 * (5 * c) ** 3
