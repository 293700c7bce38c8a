"""Every method a study compares: its task, its kind, and how figures and tables show it.

Kinds: ``learner`` (a DQN scheme of :mod:`rl`, trained per seed), ``policy`` (a planner or
baseline of the policy registry), ``exact`` (the MILP optimum), ``bound`` (a proven lower
bound) and ``certified`` (a band from a proven lower bound to a replayed plan, between which
the optimum of P1 lies: :func:`aoi_opt.certify.certify`). A study lists method names; :func:`method` looks one up.
"""

from __future__ import annotations

from dataclasses import dataclass

from aoi_opt.errors import AoiOptError

__all__ = [
    "Method",
    "METHODS",
    "LEARNERS",
    "POLICIES",
    "BOUNDS",
    "method",
    "check_methods",
    "crl_runs",
]


@dataclass(frozen=True)
class Method:
    """One compared method.

    Attributes
    ----------
    name : str
        Name in cell keys, CSV and ``--budget methods=[...]``.
    label : str
        Name in figures and tables.
    kind : str
        ``learner``, ``policy``, ``exact``, ``bound`` or ``certified``.
    task : str
        The :data:`studies.tasks.TASKS` entry that runs it.
    color, marker, linestyle : str
        Matplotlib style.
    seeded : bool
        Whether its result depends on the seed (learners, random walk); an unseeded method
        gets one cell per setting, not one per seed.
    """

    name: str
    label: str
    kind: str
    task: str
    color: str
    marker: str = "o"
    linestyle: str = "-"
    seeded: bool = False


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("c-rl", "C-RL", "learner", "learner", "tab:purple", "v", seeded=True),
        Method("co-marl", "Co-MARL", "learner", "learner", "tab:blue", "o", seeded=True),
        Method("pco-marl", "PCo-MARL", "learner", "learner", "tab:orange", "s", seeded=True),
        Method("d-marl", "D-MARL", "learner", "learner", "tab:green", "^", seeded=True),
        Method("greedy", "Greedy", "policy", "policy", "tab:brown", "D", "--"),
        Method("graph", "Graph", "policy", "policy", "tab:pink", "P", "--"),
        Method("mpc", "MPC", "policy", "policy", "tab:olive", "X", "--"),
        Method("round-robin", "Round robin", "policy", "policy", "tab:cyan", "*", ":"),
        Method("random-walk", "RW", "policy", "policy", "tab:red", "x", ":", seeded=True),
        Method("milp", "Optimum (MILP)", "exact", "milp", "black", "o", "-"),
        Method("lp", "LP relaxation", "bound", "lp", "dimgray", "_", "-."),
        Method(
            "scheduling-bound", "Scheduling bound", "bound", "scheduling-bound", "gray", "_", "-."
        ),
        Method(
            "certified", "Optimum lies in (certified)", "certified", "certified", "black", "", "-"
        ),  # fmt: skip
    )
}
LEARNERS = tuple(n for n, m in METHODS.items() if m.kind == "learner")
POLICIES = tuple(n for n, m in METHODS.items() if m.kind == "policy")
BOUNDS = tuple(n for n, m in METHODS.items() if m.kind == "bound")


def method(name: str) -> Method:
    """The :class:`Method` called ``name``."""
    if name not in METHODS:
        raise AoiOptError(f"unknown method {name!r}; allowed: {', '.join(METHODS)}")
    return METHODS[name]


def check_methods(names, allowed=None) -> tuple[str, ...]:
    """``names`` as a tuple, each checked to be a known method (and in ``allowed`` if given)."""
    names = tuple(names)
    for n in names:
        method(n)
        if allowed is not None and n not in allowed:
            raise AoiOptError(
                f"method {n!r} does not fit this study; allowed: {', '.join(allowed)}"
            )
    return names


def crl_runs(scenario, crl_uavs) -> bool:
    """Whether a study trains C-RL on ``scenario``.

    C-RL runs where its joint action space (5C)^U fits the trainer's ``max_joint_actions``
    and U is one of ``crl_uavs`` (a budget field: quick runs leave out the U whose joint
    action space costs most of the run).
    """
    from rl.config import TrainConfig

    fits = (5 * scenario.n_clusters) ** scenario.uavs <= TrainConfig().max_joint_actions
    return fits and scenario.uavs in tuple(crl_uavs)
