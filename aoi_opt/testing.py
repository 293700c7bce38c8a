"""Check a policy against proven optima from a pytest suite: :func:`assert_near_optimal`.

::

    from aoi_opt.testing import assert_near_optimal

    def test_my_policy_is_near_optimal():
        assert_near_optimal("my_pkg.policy:make", mean=0.05, worst=0.15)

The policy is anything :func:`aoi_opt.bench.bench_policy` takes: a registered name, a
``module:factory`` text, a factory ``factory(instance, **options) -> Policy`` or a policy
object. The check scores it on every instance of the suite (default ``core-v1``, shipped
with aoi-opt) and fails with an ``AssertionError`` listing the worst instances when the mean
relative gap ``(P1 - optimum) / optimum`` exceeds ``mean`` or any instance's gap exceeds
``worst``.

This module is also a pytest plugin (entry point ``pytest11``), so once aoi-opt is installed
the fixture ``near_optimal`` (this function, with the same arguments) is there in every test
without an import. See ``docs/test_near_optimal_example.py`` for a file to copy.
"""

from __future__ import annotations

try:  # the fixture needs pytest; assert_near_optimal does not
    import pytest
except ModuleNotFoundError:  # pragma: no cover
    pytest = None

__all__ = ["assert_near_optimal", "near_optimal"]


def assert_near_optimal(
    policy,
    suite="core-v1",
    mean: float = 0.05,
    worst: float | None = None,
    episodes: int = 20,
    seed: int = 0,
    options: dict | None = None,
    ids=None,
    show: int = 5,
):
    """Fail unless ``policy`` is within ``mean`` (mean gap) and ``worst`` (every gap) of the
    proven optima of ``suite``; return the :class:`~aoi_opt.bench.BenchResult` otherwise.

    Parameters
    ----------
    policy : str, callable or Policy
        See :func:`aoi_opt.bench.resolve_factory`.
    suite : str or Suite
        Shipped suite name, suite file, or a loaded :class:`~aoi_opt.suite.Suite`.
    mean : float
        Largest allowed mean relative gap over the instances (0.05 = 5%).
    worst : float, optional
        Largest allowed gap on any one instance (default: no per-instance bound).
    episodes : int
        Episodes per instance (a deterministic policy needs 1).
    seed : int
        Seed of the policy's generator.
    options : dict, optional
        Keyword options of the policy factory.
    ids : iterable of str, optional
        Check only these instances of the suite.
    show : int
        How many of the worst instances a failure lists.
    """
    from .bench import bench_policy, percent

    res = bench_policy(policy, suite, episodes=episodes, seed=seed, options=options, ids=ids)
    failures = []
    if res.mean_gap > mean:
        failures.append(f"mean gap {percent(res.mean_gap)} > {100 * mean:g}%")
    if worst is not None and res.worst.gap > worst:
        over = sum(r.gap > worst for r in res.rows)
        failures.append(f"{over} instance(s) with gap > {100 * worst:g}%")
    if res.skipped:
        failures.append(f"{len(res.skipped)} instance(s) not scored ({res.skipped[0][1]})")
    if failures:
        lines = [
            f"policy {res.policy} is not near-optimal on suite {res.suite}"
            f" ({len(res.rows)} instances, {res.episodes} episodes each): {'; '.join(failures)}.",
            "worst instances (id: P1 vs optimum, gap):",
        ]
        lines += [
            f"  {r.id}: {r.objective:.10g} vs {r.optimum:.10g}, gap {percent(r.gap)}"
            for r in res.worst_rows(show)
        ]
        raise AssertionError("\n".join(lines))
    return res


if pytest is not None:

    @pytest.fixture
    def near_optimal():
        """:func:`assert_near_optimal` as a fixture: ``near_optimal(policy, mean=..., worst=...)``."""
        return assert_near_optimal
