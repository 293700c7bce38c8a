"""Benchmark suites: instances shipped with their proven optima, optimal plans and digests.

A suite is one versioned JSON file of package data (``aoi_opt/data/suites/NAME.json``). Each
entry holds a whole instance file body (so the suite does not depend on how numpy draws
random numbers), the optimum of P1 proven by the MILP (:func:`aoi_opt.milp.solve_milp`, HiGHS
single-threaded, relative gap 1e-9), the optimal plan, the instance digest, and, where the
instance is small enough, the optimum found again by dynamic programming
(:func:`aoi_opt.dp.solve_dp`).

The suite ``core-v1`` has 32 instances: 3 x 3 to 7 x 7 grids, U = 1..4, T = 8..20, binding
``A_max``, ``A_0 > 1``, non-uniform weights, random start cells, power-heavy cases (cell side
300 m and zeta = 60, where power is over half of P1) and half duplex. :func:`generate_suite`
rebuilds it from :func:`suite_specs` deterministically (``aoi-opt suite core-v1 --regenerate``).

File format (``format = "aoi-opt/suite"``, ``version = 1``)::

    {"format": "aoi-opt/suite", "version": 1, "name": "core-v1",
     "solver": {...}, "instances": [
        {"id": "g3-u1-t8", "tags": ["dp"], "digest": "...", "instance": {...instance file...},
         "optimum": 1.23, "bound": 1.23, "average_aoi": 1.1, "mean_power_term": 0.13,
         "dp_optimum": 1.23 or null, "model_variables": 1234, "plan": {...plan file...}}]}

Examples
--------
>>> suite = load_suite("core-v1")
>>> len(suite.entries) >= 30
True
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import AoiOptError, InstanceFileError
from .instance import Instance, make_instance
from .io import read_versioned_json, write_json_atomic
from .plan import Plan, evaluate_plan
from .scenario import Scenario

__all__ = [
    "SUITE_FORMAT",
    "SUITE_VERSION",
    "DEFAULT_SUITE",
    "SuiteSpec",
    "SuiteEntry",
    "Suite",
    "suite_names",
    "suite_specs",
    "load_suite",
    "generate_suite",
    "prove_entry",
]

SUITE_FORMAT = "aoi-opt/suite"
SUITE_VERSION = 1
DEFAULT_SUITE = "core-v1"
#: Relative tolerance within which a re-proved optimum must equal the stored one.
OPTIMUM_RTOL = 1e-7
_DATA = "data/suites"


# ---------------------------------------------------------------------- recipes
@dataclass(frozen=True)
class SuiteSpec:
    """Recipe of one suite instance: scenario field overrides (over ``paper``) and a seed."""

    id: str
    overrides: dict
    seed: int
    tags: tuple[str, ...]

    def instance(self) -> Instance:
        """The instance this recipe realises (weights, if tagged, drawn from the seed)."""
        overrides = dict(self.overrides)
        if "weights" in self.tags:
            rng = np.random.default_rng([self.seed, 12])
            w = rng.uniform(0.1, 1.0, overrides["devices"])
            overrides["weights"] = [round(float(x), 6) for x in w / w.sum()]
        return make_instance(Scenario.preset("paper", **overrides), seed=self.seed)


def _core_v1() -> list[SuiteSpec]:
    """The 32 recipes of ``core-v1``: (grid, U, T, devices, features) per line.

    Full duplex at 100 m cells gives D_c = 25, so C = devices / 25; half duplex gives
    D_c = 12; power-heavy cells of 300 m give D_c = 75.
    """
    rows = [
        # id, grid, U, T, devices, a_max, extra fields, tags
        ("g3-u1-t8", 3, 1, 8, 50, 4, {}, ()),
        ("g3-u1-t10-amax", 3, 1, 10, 75, 2, {}, ("binding-amax",)),
        ("g3-u1-t8-a0", 3, 1, 8, 50, 5, {"a_init": 3}, ("a0",)),
        ("g3-u1-t8-w", 3, 1, 8, 75, 4, {}, ("weights",)),
        ("g3-u2-t8", 3, 2, 8, 75, 4, {}, ()),
        ("g3-u1-t8-half", 3, 1, 8, 30, 4, {"duplex": "half"}, ("half-duplex",)),
        ("g3-u1-t8-power", 3, 1, 8, 150, 4, {}, ("power",)),
        ("g3-u1-t9-random", 3, 1, 9, 50, 4, {"start": "random"}, ("random-start",)),
        ("g4-u1-t10", 4, 1, 10, 75, 5, {}, ()),
        ("g4-u2-t10-w-random", 4, 2, 10, 75, 5, {"start": "random"}, ("weights", "random-start")),
        ("g4-u2-t12-amax", 4, 2, 12, 150, 2, {}, ("binding-amax",)),
        ("g4-u2-t10-power", 4, 2, 10, 225, 5, {}, ("power",)),
        ("g4-u2-t10-half", 4, 2, 10, 36, 5, {"duplex": "half"}, ("half-duplex",)),
        ("g5-u2-t12", 5, 2, 12, 100, 6, {"no_fly": [[3, 3]]}, ()),
        ("g5-u2-t12-a0-w", 5, 2, 12, 100, 6, {"a_init": 4}, ("a0", "weights")),
        ("g5-u3-t12-random", 5, 3, 12, 125, 6, {"start": "random"}, ("random-start",)),
        ("g5-u2-t14-power", 5, 2, 14, 225, 6, {}, ("power",)),
        ("g5-u3-t14-half", 5, 3, 14, 60, 6, {"duplex": "half"}, ("half-duplex",)),
        ("g5-u1-t16-amax", 5, 1, 16, 100, 3, {}, ("binding-amax",)),
        ("g6-u2-t14", 6, 2, 14, 100, 6, {}, ()),
        ("g6-u3-t14-w", 6, 3, 14, 125, 6, {}, ("weights",)),
        (
            "g6-u2-t12-random-a0",
            6,
            2,
            12,
            50,
            6,
            {"start": "random", "a_init": 3},
            ("random-start", "a0"),
        ),
        ("g6-u2-t16-power", 6, 2, 16, 225, 6, {}, ("power",)),
        ("g6-u3-t14-half", 6, 3, 14, 48, 6, {"duplex": "half"}, ("half-duplex",)),
        ("g7-u2-t12", 7, 2, 12, 50, 6, {"no_fly": [[5, 5]]}, ()),
        ("g7-u2-t10-w-random", 7, 2, 10, 50, 6, {"start": "random"}, ("weights", "random-start")),
        ("g7-u4-t16", 7, 4, 16, 100, 6, {}, ()),
        ("g7-u4-t18-power", 7, 4, 18, 300, 6, {}, ("power",)),
        ("g7-u1-t12-amax", 7, 1, 12, 100, 3, {}, ("binding-amax",)),
        ("g7-u4-t20-a0-w", 7, 4, 20, 100, 6, {"a_init": 3}, ("a0", "weights")),
        ("g7-u2-t20-half", 7, 2, 20, 24, 6, {"duplex": "half"}, ("half-duplex",)),
        (
            "g7-u4-t20-power-half-w",
            7,
            4,
            20,
            150,
            6,
            {"duplex": "half"},
            ("power", "half-duplex", "weights"),
        ),
    ]
    specs = []
    for n, (ident, grid, uavs, horizon, devices, a_max, extra, tags) in enumerate(rows):
        fields = {
            "grid_x": grid,
            "grid_y": grid,
            "devices": devices,
            "uavs": uavs,
            "horizon": horizon,
            "a_max": a_max,
            "no_fly": [],
            **extra,
        }
        if "power" in tags:
            fields.update(cell_side=300.0, zeta=60.0)
        specs.append(SuiteSpec(ident, fields, seed=100 + n, tags=tuple(tags)))
    return specs


_RECIPES: dict[str, Callable[[], list[SuiteSpec]]] = {"core-v1": _core_v1}


def suite_names() -> list[str]:
    """Names of the suites aoi-opt ships."""
    return sorted(_RECIPES)


def suite_specs(name: str = DEFAULT_SUITE) -> list[SuiteSpec]:
    """The recipes of suite ``name``."""
    if name not in _RECIPES:
        raise AoiOptError(f"--suite: unknown suite {name!r}; allowed: {', '.join(suite_names())}")
    return _RECIPES[name]()


# ---------------------------------------------------------------------- loaded suites
@dataclass(frozen=True, eq=False)
class SuiteEntry:
    """One instance of a suite with its proven optimum.

    Attributes
    ----------
    id : str
    tags : tuple of str
        Features it covers (``power``, ``half-duplex``, ``binding-amax``, ...).
    instance : Instance
    optimum : float
        Proven optimum of P1 (the optimal plan's replayed score).
    bound : float
        The MILP's dual bound (``<= optimum``, within 1e-9 relative).
    plan : Plan
        An optimal plan.
    dp_optimum : float or None
        The optimum found again by DP, where the instance is small enough.
    model_variables : int
        Size of the MILP model (a proxy of how fast it re-proves).
    """

    id: str
    tags: tuple[str, ...]
    instance: Instance
    optimum: float
    bound: float
    average_aoi: float
    mean_power_term: float
    plan: Plan
    dp_optimum: float | None
    model_variables: int

    @property
    def digest(self) -> str:
        return self.instance.digest


@dataclass(frozen=True, eq=False)
class Suite:
    """A loaded suite: ``name``, format ``version`` and its entries in file order."""

    name: str
    version: int
    entries: tuple[SuiteEntry, ...]
    solver: dict

    def __getitem__(self, ident: str) -> SuiteEntry:
        for e in self.entries:
            if e.id == ident:
                return e
        raise AoiOptError(f"suite {self.name} has no instance {ident!r}")

    def select(self, ids) -> Suite:
        """A sub-suite of the entries named in ``ids`` (in suite order)."""
        wanted = set(ids)
        for ident in wanted:
            self[ident]  # noqa: B018  (raises for an unknown id)
        kept = tuple(e for e in self.entries if e.id in wanted)
        return Suite(self.name, self.version, kept, self.solver)

    def quickest(self, n: int) -> list[SuiteEntry]:
        """The ``n`` entries of smallest MILP model (the quickest to re-prove)."""
        return sorted(self.entries, key=lambda e: (e.model_variables, e.id))[:n]


def _suite_path(name_or_path: str | Path) -> Path:
    text = str(name_or_path)
    if text in _RECIPES:
        return Path(str(resources.files("aoi_opt").joinpath(_DATA, f"{text}.json")))
    path = Path(text)
    if path.suffix == ".json" or path.exists():
        return path
    raise AoiOptError(
        f"--suite: {text!r} is neither a shipped suite ({', '.join(suite_names())}) nor a suite file"
    )


def load_suite(name_or_path: str | Path = DEFAULT_SUITE, check: bool = True) -> Suite:
    """Read a shipped suite by name, or a suite file by path.

    With ``check`` every instance's digest is compared with the stored one and every optimal
    plan is replayed: its score must equal the stored optimum (rtol 1e-9), so a corrupted or
    hand-edited file is refused (:class:`~aoi_opt.errors.InstanceFileError`).
    """
    path = _suite_path(name_or_path)
    data = read_versioned_json(path, SUITE_FORMAT, (SUITE_VERSION,))
    entries = []
    try:
        rows = data["instances"]
        for row in rows:
            inst = Instance.from_dict(row["instance"])
            plan = Plan.from_dict(row["plan"])
            entry = SuiteEntry(
                id=str(row["id"]),
                tags=tuple(row.get("tags", ())),
                instance=inst,
                optimum=float(row["optimum"]),
                bound=float(row["bound"]),
                average_aoi=float(row["average_aoi"]),
                mean_power_term=float(row["mean_power_term"]),
                plan=plan,
                dp_optimum=None if row.get("dp_optimum") is None else float(row["dp_optimum"]),
                model_variables=int(row["model_variables"]),
            )
            if check:
                _check_entry(entry, row["digest"], path)
            entries.append(entry)
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, InstanceFileError):
            raise
        raise InstanceFileError(f"{path}: malformed suite entry ({exc!r})") from None
    return Suite(
        str(data.get("name", path.stem)),
        int(data["version"]),
        tuple(entries),
        dict(data.get("solver", {})),
    )


def _check_entry(entry: SuiteEntry, digest: str, path: Path) -> None:
    if entry.instance.digest != digest:
        raise InstanceFileError(
            f"{path}: instance {entry.id} has digest {entry.instance.digest}, the file says {digest}"
        )
    score = evaluate_plan(entry.instance, entry.plan).objective
    if not math.isclose(score, entry.optimum, rel_tol=1e-9, abs_tol=1e-12):
        raise InstanceFileError(
            f"{path}: the plan of {entry.id} scores {score!r}, not the stored optimum {entry.optimum!r}"
        )


# ---------------------------------------------------------------------- proving
def prove_entry(instance: Instance, time_limit: float | None = 300.0) -> dict:
    """Prove the optimum of ``instance``: MILP (HiGHS, 1 thread, gap 1e-9), and DP if it fits.

    Returns
    -------
    dict
        ``optimum``, ``bound``, ``average_aoi``, ``mean_power_term``, ``dp_optimum`` (or
        None), ``model_variables`` and ``plan`` (a :class:`~aoi_opt.plan.Plan`).

    Raises
    ------
    AoiOptError
        If the MILP does not prove optimality within ``time_limit`` s, or DP disagrees.
    """
    from .dp import solve_dp
    from .milp import solve_milp

    res = solve_milp(instance, time_limit=time_limit, rel_gap=1e-9, threads=1)
    if res.status != "optimal":
        raise AoiOptError(
            f"instance {instance.digest}: MILP status {res.status} within {time_limit} s; shrink it"
        )
    dp_opt = None
    try:
        dp = solve_dp(instance)
    except AoiOptError:  # too large for exhaustive DP
        pass
    else:
        dp_opt = dp.objective
        if not math.isclose(dp_opt, res.objective, rel_tol=OPTIMUM_RTOL, abs_tol=1e-9):
            raise AoiOptError(
                f"instance {instance.digest}: DP optimum {dp_opt!r} != MILP optimum {res.objective!r}"
            )
    score = evaluate_plan(instance, res.plan)
    plan = Plan(res.plan.moves, res.plan.clusters, instance.digest, {"method": "milp"})
    return {
        "optimum": score.objective,
        "bound": res.bound,
        "average_aoi": score.average_aoi,
        "mean_power_term": score.mean_power_term,
        "dp_optimum": dp_opt,
        "model_variables": int(res.extra["variables"]),
        "plan": plan,
    }


def _cap_binds(instance: Instance, plan: Plan) -> bool:
    """True if, along the replay of ``plan``, a cluster at age A_max goes unserved (so the
    cap, not the frame count, sets its next age)."""
    from .rollout import replay
    from .simulator import SwarmSimulator

    for t, frame in enumerate(replay(plan, SwarmSimulator(instance))):
        unserved = np.ones(instance.n_clusters, dtype=bool)
        unserved[plan.clusters[t]] = False
        if (frame.state.ages[0][unserved] >= instance.scenario.a_max).any():
            return True
    return False


def generate_suite(
    name: str = DEFAULT_SUITE,
    out: str | Path | None = None,
    progress: bool = True,
    time_limit: float | None = 300.0,
) -> dict:
    """Rebuild suite ``name`` from its recipes: realise, prove, and write it atomically.

    Deterministic: the same aoi-opt and HiGHS give the same file. Each finished instance is
    kept in ``OUT.partial.json``, so a stopped run resumes where it stopped; the suite file
    itself is written once, whole. A power-tagged recipe must have power over half of P1
    at the optimum, else this raises (the recipe is wrong, not the solver).

    Returns the file body (also written to ``out`` if given).
    """
    from importlib.metadata import version

    specs = suite_specs(name)
    partial = Path(f"{out}.partial.json") if out is not None else None
    done: dict[str, dict] = {}
    if partial is not None and partial.exists():
        for row in read_versioned_json(partial, SUITE_FORMAT, (SUITE_VERSION,))["instances"]:
            done[row["digest"]] = row
    body = {
        "format": SUITE_FORMAT,
        "version": SUITE_VERSION,
        "name": name,
        "generator": f"aoi-opt suite {name} --regenerate",
        "solver": {
            "milp": "HiGHS",
            "highspy_version": version("highspy"),
            "threads": 1,
            "mip_rel_gap": 1e-9,
            "dp_cross_check": "where (5C)^U fits the DP budget",
        },
        "instances": [],
    }
    for n, spec in enumerate(specs, 1):
        inst = spec.instance()
        row = done.get(inst.digest)
        if row is None:
            proof = prove_entry(inst, time_limit=time_limit)
            if "power" in spec.tags and not proof["mean_power_term"] > 0.5 * proof["optimum"]:
                raise AoiOptError(f"recipe {spec.id}: power is not over half of P1 at the optimum")
            if "binding-amax" in spec.tags and not _cap_binds(inst, proof["plan"]):
                raise AoiOptError(f"recipe {spec.id}: A_max does not bind at the optimum")
            tags = list(spec.tags) + (["dp"] if proof["dp_optimum"] is not None else [])
            row = {
                "id": spec.id,
                "tags": tags,
                "digest": inst.digest,
                "optimum": proof["optimum"],
                "bound": proof["bound"],
                "average_aoi": proof["average_aoi"],
                "mean_power_term": proof["mean_power_term"],
                "dp_optimum": proof["dp_optimum"],
                "model_variables": proof["model_variables"],
                "instance": inst.to_dict(),
                "plan": proof["plan"].to_dict(),
            }
            if partial is not None:
                write_json_atomic(partial, {**body, "instances": [*done.values(), row]})
            done[inst.digest] = row
        body["instances"].append(row)
        if progress:
            print(
                f"[{n}/{len(specs)}] {spec.id}: optimum {row['optimum']:.10g}"
                f"{'' if row['dp_optimum'] is None else ' (DP agrees)'}",
                file=sys.stderr,
                flush=True,
            )
    if out is not None:
        write_json_atomic(out, body)
        partial.unlink(missing_ok=True)
    return body


# ---------------------------------------------------------------------- command
def _arguments(p) -> None:
    p.add_argument(
        "suite",
        nargs="?",
        default=DEFAULT_SUITE,
        metavar="NAME|FILE",
        help=f"default {DEFAULT_SUITE}",
    )
    p.add_argument(
        "--regenerate",
        action="store_true",
        help="rebuild the suite from its recipes (minutes; HiGHS single-threaded) into --out",
    )
    p.add_argument(
        "--out", metavar="FILE", help="file --regenerate writes (resumes from FILE.partial.json)"
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="with --regenerate: compare the rebuilt optima and digests with the shipped suite",
    )
    p.add_argument(
        "--export", metavar="DIR", help="write DIR/ID.instance.json and DIR/ID.plan.json"
    )
    p.add_argument("--json", action="store_true", help="list the instances as JSON")


def _run(args) -> int:
    from .cli import print_json
    from .results import fmt

    if args.regenerate:
        if args.out is None:
            raise AoiOptError("--regenerate needs --out FILE")
        body = generate_suite(args.suite, out=args.out, progress=True)
        if args.check:
            shipped = {e.id: e for e in load_suite(args.suite).entries}
            bad = [
                row["id"]
                for row in body["instances"]
                if row["id"] not in shipped
                or row["digest"] != shipped[row["id"]].digest
                or not math.isclose(
                    row["optimum"], shipped[row["id"]].optimum, rel_tol=OPTIMUM_RTOL
                )
            ]
            if bad or len(body["instances"]) != len(shipped):
                print(
                    f"regenerated suite differs from the shipped one: {', '.join(bad) or 'count'}"
                )
                return 1
            print(
                f"regenerated {len(shipped)} instances: digests and optima match the shipped suite"
            )
        print(f"wrote {args.out}")
        return 0
    suite = load_suite(args.suite)
    if args.export:
        out = Path(args.export)
        for e in suite.entries:
            e.instance.save(out / f"{e.id}.instance.json")
            e.plan.save(out / f"{e.id}.plan.json")
        print(f"wrote {2 * len(suite.entries)} files to {out}")
        return 0
    rows = [
        {
            "id": e.id,
            "grid": f"{e.instance.scenario.grid_x}x{e.instance.scenario.grid_y}",
            "uavs": e.instance.scenario.uavs,
            "horizon": e.instance.scenario.horizon,
            "clusters": e.instance.n_clusters,
            "optimum": e.optimum,
            "dp_optimum": e.dp_optimum,
            "digest": e.digest,
            "tags": list(e.tags),
        }
        for e in suite.entries
    ]
    if args.json:
        print_json({"suite": suite.name, "version": suite.version, "instances": rows})
        return 0
    width = max(len(r["id"]) for r in rows)
    print(f"suite {suite.name} (format version {suite.version}), {len(rows)} instances")
    for r in rows:
        print(
            f"{r['id']:<{width}}  {r['grid']:>3}  U={r['uavs']}  T={r['horizon']:<2}  C={r['clusters']}"
            f"  optimum {fmt(r['optimum']):>12}  {r['digest']}  {','.join(r['tags'])}"
        )
    return 0


def _command():
    from .cli import Command

    return Command(
        "suite",
        "list, export or regenerate a benchmark suite of instances with proven optima",
        _arguments,
        _run,
    )


SUITE = _command()
