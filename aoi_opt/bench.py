"""Score a policy on a benchmark suite against the proven optima: ``aoi-opt bench``.

:func:`bench_policy` runs a policy on every instance of a suite (:mod:`aoi_opt.suite`) and
reports, per instance, its P1 (mean over episodes) and its relative gap to the optimum,
``(P1 - optimum) / optimum``, and over the suite the mean gap, the worst gap and the 95%
Student-t interval of the mean gap (over instances).

A policy is named in one of four ways (:func:`resolve_factory`):

- a registered name (entry-point group ``aoi_opt.policies``: ``greedy``, ``round-robin``, ...);
- ``module:factory``, a user's own callable ``factory(instance, **options) -> Policy``;
- a callable factory itself (from Python);
- a policy object (from Python), used as it is on every instance.

A learned policy is registered too (``co-marl`` with ``--option checkpoint=FILE``); it was
trained on one instance and refuses the others: such instances are listed as ``skipped``
with the reason, and the summary covers the instances scored.
"""

from __future__ import annotations

import argparse
import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import AoiOptError
from .policy import Policy, evaluate_policy, mean_ci
from .suite import DEFAULT_SUITE, Suite, load_suite

__all__ = ["BenchRow", "BenchResult", "bench_policy", "resolve_factory", "percent", "BENCH"]


@dataclass(frozen=True)
class BenchRow:
    """One instance: the policy's P1 (mean over episodes, with its 95% half-width), the
    optimum, and the relative gap ``(objective - optimum) / optimum``."""

    id: str
    instance_digest: str
    objective: float
    objective_ci95: float
    optimum: float
    gap: float
    average_aoi: float
    mean_power_term: float
    illegal_moves: int

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class BenchResult:
    """A policy's score on a suite; ``skipped`` lists ``(id, reason)`` of unscored instances."""

    policy: str
    suite: str
    suite_version: int
    episodes: int
    policy_seed: int
    policy_options: dict
    rows: tuple[BenchRow, ...]
    skipped: tuple[tuple[str, str], ...]

    @property
    def gaps(self) -> np.ndarray:
        """Relative gap of each scored instance, shape (n,)."""
        return np.array([r.gap for r in self.rows])

    @property
    def mean_gap(self) -> float:
        return float(self.gaps.mean())

    @property
    def gap_ci95(self) -> float:
        return mean_ci(self.gaps)[1]

    @property
    def worst(self) -> BenchRow:
        return max(self.rows, key=lambda r: r.gap)

    def worst_rows(self, n: int = 5) -> list[BenchRow]:
        """The ``n`` instances of largest gap, largest first."""
        return sorted(self.rows, key=lambda r: -r.gap)[:n]

    def to_record(self) -> dict:
        """The ``--json`` result record (:mod:`aoi_opt.results`)."""
        from .results import make_record

        return make_record(
            "bench",
            policy=self.policy,
            suite=self.suite,
            suite_version=self.suite_version,
            episodes=self.episodes,
            policy_seed=self.policy_seed,
            policy_options=self.policy_options,
            summary={
                "n_instances": len(self.rows),
                "mean_gap": self.mean_gap,
                "worst_gap": self.worst.gap,
                "worst_id": self.worst.id,
                "gap_ci95": self.gap_ci95,
            },
            instances=[r.to_dict() for r in self.rows],
            skipped=[{"id": i, "reason": why} for i, why in self.skipped],
        )


def percent(x: float) -> str:
    """``x`` as a percentage with 4 decimals; a rounding residue like -1e-16 shows as 0."""
    if not math.isfinite(x):
        return "n/a"
    return f"{round(100 * x, 4) + 0.0:.4f}%"


def resolve_factory(policy) -> tuple[str, Callable]:
    """``(name, factory)`` of a registered name, ``module:factory`` text, callable or policy."""
    if isinstance(policy, str):
        if ":" in policy:
            module, _, attr = policy.partition(":")
            try:
                factory = getattr(importlib.import_module(module), attr)
            except ImportError as exc:
                raise AoiOptError(f"--policy {policy}: cannot import {module}: {exc}") from None
            except AttributeError:
                raise AoiOptError(
                    f"--policy {policy}: {module} has no attribute {attr!r}"
                ) from None
            if not callable(factory):
                raise AoiOptError(f"--policy {policy}: {attr} is not callable")
            return policy, factory
        from .registry import make_policy, policy_names

        if policy not in policy_names():
            raise AoiOptError(
                f"--policy: unknown policy {policy!r}; allowed: {', '.join(policy_names())}, or module:factory"
            )
        return policy, lambda instance, **options: make_policy(policy, instance, **options)
    if isinstance(policy, Policy) and not isinstance(policy, type):
        return policy.name, lambda instance, **options: policy
    if callable(policy):
        return getattr(policy, "__name__", repr(policy)), policy
    raise AoiOptError(
        f"policy: {policy!r} is neither a name, module:factory, a factory nor a policy"
    )


def bench_policy(
    policy,
    suite: str | Suite = DEFAULT_SUITE,
    episodes: int = 100,
    seed: int = 0,
    options: dict | None = None,
    batch_size: int = 1024,
    ids=None,
    progress: Callable[[str], None] | None = None,
) -> BenchResult:
    """Score ``policy`` on every instance of ``suite`` (or those in ``ids``).

    Parameters
    ----------
    policy : str, callable or Policy
        See :func:`resolve_factory`.
    suite : str or Suite
        Shipped suite name, suite file path, or a loaded suite.
    episodes : int
        Episodes per instance (a deterministic policy scores the same in each).
    seed : int
        Seed of the policy's generator on every instance.
    options : dict, optional
        Keyword options of the factory.
    ids : iterable of str, optional
        Score only these instances.
    progress : callable, optional
        Called with one line per instance.

    Raises
    ------
    AoiOptError
        If the policy is unknown or no instance could be scored (with the reasons).
    """
    options = dict(options or {})
    name, factory = resolve_factory(policy)
    loaded = suite if isinstance(suite, Suite) else load_suite(suite)
    if ids:
        loaded = loaded.select(ids)
    rows, skipped = [], []
    for entry in loaded.entries:
        try:
            pol = factory(entry.instance, **options)
        except TypeError as exc:
            raise AoiOptError(f"policy {name!r} rejects its options {options}: {exc}") from None
        except AoiOptError as exc:  # e.g. a checkpoint trained on another instance
            skipped.append((entry.id, str(exc)))
            continue
        score = evaluate_policy(pol, entry.instance, episodes, batch_size=batch_size, seed=seed)
        gap = (score.objective - entry.optimum) / abs(entry.optimum)
        ci = score.objective_ci if math.isfinite(score.objective_ci) else 0.0
        rows.append(
            BenchRow(
                id=entry.id,
                instance_digest=entry.digest,
                objective=score.objective,
                objective_ci95=ci,
                optimum=entry.optimum,
                gap=gap,
                average_aoi=score.average_aoi,
                mean_power_term=score.power_term,
                illegal_moves=score.illegal_moves,
            )
        )
        if progress is not None:
            progress(f"{entry.id}: P1 {score.objective:.10g}, gap {percent(gap)}")
    if not rows:
        reasons = "; ".join(f"{i}: {why}" for i, why in skipped[:3])
        raise AoiOptError(f"policy {name!r} scored no instance of suite {loaded.name} ({reasons})")
    return BenchResult(
        policy=name,
        suite=loaded.name,
        suite_version=loaded.version,
        episodes=episodes,
        policy_seed=seed,
        policy_options=options,
        rows=tuple(rows),
        skipped=tuple(skipped),
    )


# ---------------------------------------------------------------------- command
def _arguments(p: argparse.ArgumentParser) -> None:
    from .cli import add_episode_arguments, add_policy_arguments

    add_policy_arguments(p, "--option", factories=True)
    p.add_argument(
        "--suite",
        default=DEFAULT_SUITE,
        metavar="NAME|FILE",
        help=f"shipped suite or suite file (default: {DEFAULT_SUITE}; list: aoi-opt suite)",
    )
    p.add_argument(
        "--id", action="append", default=[], metavar="ID", help="only this instance (repeatable)"
    )
    add_episode_arguments(p, "episodes per instance", batch=False)
    p.add_argument("--json", action="store_true", help="print one JSON result record")


def _run(args: argparse.Namespace) -> int:
    import sys

    from .cli import policy_options, print_json
    from .results import fmt

    options = policy_options(args.option, "--option")
    report = (
        None
        if args.json or not sys.stderr.isatty()
        else (lambda line: print(line, file=sys.stderr))
    )
    res = bench_policy(
        args.policy,
        args.suite,
        episodes=args.episodes,
        seed=args.policy_seed,
        options=options,
        ids=args.id,
        progress=report,
    )
    if args.json:
        print_json(res.to_record())
        return 0
    width = max(len(r.id) for r in res.rows)
    print(
        f"policy {res.policy} on suite {res.suite} (v{res.suite_version}), {res.episodes} episodes per instance"
    )
    print(f"{'instance':<{width}}  {'P1':>16}  {'optimum':>16}  {'gap':>10}")
    for r in res.rows:
        print(
            f"{r.id:<{width}}  {fmt(r.objective):>16}  {fmt(r.optimum):>16}  {percent(r.gap):>10}"
        )
    for ident, why in res.skipped:
        print(f"{ident:<{width}}  skipped: {why}")
    print(
        f"mean gap {percent(res.mean_gap)} ± {percent(res.gap_ci95)} (95% CI over"
        f" {len(res.rows)} instances), worst {percent(res.worst.gap)} ({res.worst.id})"
    )
    return 0


def _command():
    from .cli import Command

    return Command(
        "bench",
        "score a policy on a benchmark suite against the proven optima (gap per instance)",
        _arguments,
        _run,
    )


BENCH = _command()
