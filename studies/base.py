"""What a study is, the catalogue of studies, and :func:`run_study`, which runs one end to end.

A :class:`Study` turns a *budget* (a frozen dataclass of episodes, seeds, settings, methods;
:class:`Budget`) into a grid of cells, and the finished cell records into a report: figures,
a markdown table, and the table printed by the CLI. Each budget has the paper's values as its
defaults and a ``QUICK`` set of reductions for ``--quick``; ``--seeds``, ``--episodes`` and
``--budget KEY=VALUE`` override single fields.

:func:`run_study` writes, under the study folder (default ``runs/NAME``)::

    study.json      the study, its budget, the package version, the cell keys
    cells/          one record per cell (written as each finishes; see studies.runner)
    cells.csv       every cell, tidy (studies.outputs)
    cells.json      every record, in full
    results.md      the markdown report (tables, figure links, notes)
    *.png, *.pdf    the figures
"""

from __future__ import annotations

import dataclasses
import fnmatch
import importlib
import sys
import time
import typing
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from aoi_opt import __version__
from aoi_opt.errors import AoiOptError
from aoi_opt.io import atomic_write_bytes, write_json_atomic
from aoi_opt.validate import as_float, as_int, as_list

from .cells import Cell, jsonable
from .outputs import write_cells_csv, write_cells_json
from .runner import RunSummary, make_executor, run_cells, select_cells, study_lock

__all__ = [
    "StudyOptions",
    "Budget",
    "LearnerBudget",
    "Study",
    "StudyReport",
    "StudyOutcome",
    "STUDY_MODULES",
    "study_names",
    "get_study",
    "run_study",
]

#: Study name -> module holding its ``STUDY`` object (imported on demand).
STUDY_MODULES: dict[str, str] = {
    "optimality-gap": "studies.optimality_gap",
    "trajectories": "studies.trajectories",
    "fig-rate": "studies.sweeps",
    "fig-uavs": "studies.sweeps",
    "table-complexity": "studies.table_complexity",
    "learner-settings": "studies.learner_settings",
}


@dataclass(frozen=True)
class StudyOptions:
    """What the user asks of a study's budget.

    Attributes
    ----------
    quick : bool
        Apply the budget's ``QUICK`` reductions (minutes, not hours).
    seeds : int, optional
        Number of seeds (overrides the budget's ``seeds``).
    episodes : int, optional
        Training episodes of every learner (overrides the budget's ``episodes``).
    budget : tuple of (str, value)
        Any other budget field, applied last (``--budget KEY=VALUE``).
    """

    quick: bool = False
    seeds: int | None = None
    episodes: int | None = None
    budget: tuple[tuple[str, Any], ...] = ()


#: DQN settings of ``--quick`` learners. The defaults (rl/config.py) take 1/16 gradient step
#: per frame at the paper's 6 M-frame budget; a few thousand episodes need more steps per frame
#: and an earlier start to learn at all (the settings of tests/test_rl_quality.py). They keep
#: the paper's reward, the plain DQN targets (``double`` False) and the paper's rate with which
#: the quick figures were measured: Double DQN, now the default, was chosen at the paper's scale
#: (``learner-settings``), and the short-run rate 1e-3 on runs of 400 episodes.
QUICK_DQN: dict[str, Any] = {
    "lr_decay_to": 1.0,  # the constant step of the quick figures at every cluster count
    "reward": "paper",
    "double": False,
    "lr": 1e-4,
    "learning_starts": 500,
    "updates_per_frame": 0.25,
    "target_period": 200,
}


def learner_cell_params(
    train: dict[str, Any], changes: dict[str, Any] | None, instance: dict[str, Any], method: str
) -> dict[str, Any]:
    """Cell parameters ``train`` and ``dqn`` of the learner ``method`` (a scheme), every
    setting written out.

    ``dqn`` holds every :class:`rl.config.DQNConfig` field (the defaults with ``changes``
    applied) but those at their :data:`rl.config.KEY_NEUTRAL` value, and ``train`` the given :class:`rl.config.TrainConfig` fields, with the settings
    that follow the budget (``envs``, ``updates_per_frame``, ``learning_starts``,
    ``target_period``...) filled in as the trainer fills them in
    (:func:`rl.config.budget_defaults`, for the scheme and for the horizon and the cluster
    count of ``instance``, an :func:`studies.tasks.instance_spec`). So a cell's key
    says what it trains with: when a default or a budget rule changes, the cells it changes get
    new keys and run again instead of passing an old record off as new.
    """
    from rl.config import KEY_NEUTRAL, DQNConfig, TrainConfig, budget_defaults

    from .tasks import spec_scenario

    scenario = spec_scenario(instance)
    config, dqn = budget_defaults(
        TrainConfig(**train, scheme=method),
        DQNConfig.from_dict(dict(changes or {})),
        scenario.horizon,
        scenario.n_clusters,
        scenario.uavs,
    )
    keyed = {k: v for k, v in dqn.to_dict().items() if KEY_NEUTRAL.get(k, object()) != v}
    return {"train": {**train, "envs": config.envs}, "dqn": keyed}


@dataclass(frozen=True)
class Budget:
    """Base of the study budgets. Subclasses are frozen dataclasses whose defaults are the
    paper's budgets; ``QUICK`` maps field names to the values of ``--quick``."""

    QUICK: ClassVar[dict[str, Any]] = {}

    @classmethod
    def resolve(cls, options: StudyOptions) -> Budget:
        """The budget that ``options`` asks for (``QUICK``, then seeds/episodes, then ``budget``)."""
        names = {f.name: f for f in dataclasses.fields(cls)}
        values: dict[str, Any] = dict(cls.QUICK) if options.quick else {}
        for name, value in (("seeds", options.seeds), ("episodes", options.episodes)):
            if value is not None:
                if name not in names:
                    raise AoiOptError(f"--{name}: this study has no {name}")
                values[name] = value
        for name, value in options.budget:
            if name not in names:
                raise AoiOptError(
                    f"--budget {name}: unknown budget field; allowed: {', '.join(sorted(names))}"
                )
            values[name] = value
        hints = typing.get_type_hints(cls)
        for name, value in list(values.items()):
            values[name] = _typed(name, value, hints[name])
        budget = cls(**values)
        budget.validate()
        return budget

    def validate(self) -> None:
        """Raise :class:`AoiOptError` naming a bad field (subclasses extend this).

        Every field is checked against its annotation (:func:`_typed`), so a bad value is
        refused here, before any cell starts, not found failing in every cell.
        """
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            _typed(f.name, getattr(self, f.name), hints[f.name])

    def to_dict(self) -> dict[str, Any]:
        return jsonable(dataclasses.asdict(self))

    def describe(self) -> str:
        """One line naming the budget's size (for figure notes and tables)."""
        parts = []
        for name in ("episodes", "seeds", "eval_episodes", "repeats"):
            if hasattr(self, name):
                parts.append(f"{name.replace('_', ' ')} {getattr(self, name)}")
        if getattr(self, "episodes_for", None):
            parts.append(
                "episodes " + ", ".join(f"{n} for {p}" for p, n in self.episodes_for.items())
            )
        if getattr(self, "dqn", None):
            parts.append("DQN " + ", ".join(f"{k}={v}" for k, v in self.dqn.items()))
        return ", ".join(parts)


@dataclass(frozen=True)
class LearnerBudget(Budget):
    """Base of the budgets of studies that train learners: the training run of every learner.

    Attributes
    ----------
    episodes : int
        Training episodes of each learner (the paper's 100 000).
    envs : int
        Parallel environments of each training run.
    dqn : dict
        :class:`rl.config.DQNConfig` fields to change; empty means the documented defaults.
    eval_every : int
        Episodes between greedy evaluations of each learner during training, recorded as its
        cell's learning curve (``curve.eval_*``), so that a figure's record shows whether its
        learners had converged; 0 (the default): none, only the final score.
    episodes_for : dict
        Training episodes of the learner cells whose key matches a shell pattern, in place of
        ``episodes`` (the first pattern that matches wins), e.g. ``{"c-rl/U2/*": 100000}``: a
        figure whose learners converge at different budgets trains each at its own, and such
        a cell's key is the one it has in a study run at that budget throughout.
    """

    episodes: int = 100_000
    envs: int = 64
    dqn: dict = field(default_factory=dict)
    eval_every: int = 0
    episodes_for: dict = field(default_factory=dict)

    def episodes_of(self, key: str | None) -> int:
        """Training episodes of the learner cell ``key`` (``episodes`` where no pattern of
        ``episodes_for`` matches it, or where ``key`` is None)."""
        if key is not None:
            for pattern, episodes in self.episodes_for.items():
                if fnmatch.fnmatchcase(key, pattern):
                    return episodes
        return self.episodes

    def learner_params(
        self, instance: dict[str, Any], method: str, key: str | None = None
    ) -> dict[str, Any]:
        """Cell parameters of the learner ``method`` under this budget on ``instance`` (an
        instance spec), for the cell ``key`` (:meth:`episodes_of`): its training run and DQN
        settings, written out (:func:`learner_cell_params`)."""
        train: dict[str, Any] = {"episodes": self.episodes_of(key), "envs": self.envs}
        if self.eval_every:  # only then in the key: budgets without evaluations keep theirs
            # One episode per evaluation, as the final score: the greedy policy is
            # deterministic on these instances.
            train.update(eval_every=self.eval_every, eval_episodes=1)
        return learner_cell_params(train, self.dqn, instance, method)

    def validate(self) -> None:
        """:meth:`Budget.validate`, then ``episodes``, ``envs`` and ``dqn`` against
        :mod:`rl.config`, so bad learner settings are refused before any cell trains."""
        super().validate()
        from rl.config import DQNConfig, TrainConfig

        try:
            DQNConfig.from_dict(dict(self.dqn))
        except AoiOptError as exc:
            raise AoiOptError(f"budget dqn: {exc}") from None
        try:
            TrainConfig(episodes=self.episodes, envs=self.envs, eval_every=self.eval_every)
        except AoiOptError as exc:
            raise AoiOptError(f"budget: {exc}") from None
        for pattern, episodes in self.episodes_for.items():
            as_int(episodes, f"budget episodes_for[{pattern!r}]", 1, _AT_MOST["episodes"])
            try:
                TrainConfig(episodes=episodes, envs=self.envs, eval_every=self.eval_every)
            except AoiOptError as exc:
                raise AoiOptError(f"budget episodes_for[{pattern!r}]: {exc}") from None

    def check_episodes_for(self, keys: Iterable[str]) -> None:
        """Refuse a pattern of ``episodes_for`` that matches none of the learner cells ``keys``
        (a misspelt pattern would otherwise train every cell at ``episodes`` unnoticed)."""
        keys = list(keys)
        for pattern in self.episodes_for:
            if not any(fnmatch.fnmatchcase(k, pattern) for k in keys):
                example = f" (keys look like {keys[0]!r})" if keys else ""
                raise AoiOptError(
                    f"budget episodes_for: pattern {pattern!r} matches no learner cell of"
                    f" this study{example}"
                )

    def episodes_note(self) -> str:
        """``N episodes`` and, with ``episodes_for``, the cells trained at another budget."""
        others = "; ".join(f"{n} for the cells {p}" for p, n in self.episodes_for.items())
        return f"{self.episodes} episodes" + (f" ({others})" if others else "")


#: Integer budget fields (or their entries) that count something and so must be >= 1; every
#: other integer (seeds of instances, say) must be >= 0, and every float finite and > 0.
_AT_LEAST_ONE = frozenset(
    {"seeds", "episodes", "eval_episodes", "envs", "repeats", "uavs", "horizons", "horizon",
     "crl_uavs"}
)  # fmt: skip
#: Upper bounds of the fields that multiply the number of cells or their size, so that a
#: budget cannot ask for more cells than memory holds before one runs (seeds = 10^6 would
#: build tens of millions of cells): the paper's budgets sit far below each.
_AT_MOST = {"seeds": 1000, "repeats": 10_000, "eval_episodes": 10**7, "episodes": 10**9}


def _typed(name: str, value: Any, hint: Any) -> Any:
    """``value`` checked against budget field ``name``'s annotation ``hint``, lists as tuples.

    Raises
    ------
    AoiOptError
        ``budget NAME: got ...; must be ...``, naming the field and what it allows.
    """
    field_name = f"budget {name}"
    origin = typing.get_origin(hint)
    if origin is tuple:
        (item, *_rest) = typing.get_args(hint)
        entries = as_list(value, field_name, f"a list of {getattr(item, '__name__', item)}")
        return tuple(_typed(name, v, item) for v in entries)
    if hint is bool:
        if not isinstance(value, bool):
            raise AoiOptError(f"{field_name}: got {value!r}; must be true or false")
        return value
    if hint is int:
        return as_int(value, field_name, 1 if name in _AT_LEAST_ONE else 0, _AT_MOST.get(name))
    if hint is float:
        return as_float(value, field_name, lo=0.0, lo_open=True)
    if hint is str:
        if not isinstance(value, str):
            raise AoiOptError(f"{field_name}: got {value!r}; must be text")
        return value
    if hint is dict or origin is dict:
        if not isinstance(value, dict):
            raise AoiOptError(f"{field_name}: got {value!r}; must be a JSON object")
        return value
    return value


@dataclass
class StudyReport:
    """What a study's report step produced.

    Attributes
    ----------
    markdown : str
        Body of ``results.md``.
    table : str
        What the CLI prints (a plain-text or markdown table).
    files : list of Path
        Figures and extra files written.
    checks : list of str
        Sanity violations found (empty when every check holds).
    """

    markdown: str
    table: str
    files: list[Path] = field(default_factory=list)
    checks: list[str] = field(default_factory=list)


class Study:
    """Base of a study: subclasses set ``name``, ``help``, ``budget_class`` and implement
    :meth:`cells` and :meth:`report`."""

    name: str = "study"
    help: str = ""
    budget_class: type[Budget] = Budget

    def budget(self, options: StudyOptions) -> Budget:
        return self.budget_class.resolve(options)

    def cells(self, budget: Budget) -> list[Cell]:  # pragma: no cover
        raise NotImplementedError

    def report(
        self, records: list[dict], budget: Budget, out_dir: Path, quick: bool
    ) -> StudyReport:  # pragma: no cover
        raise NotImplementedError


@dataclass
class StudyOutcome:
    """What :func:`run_study` did: the folder, budget, run summary, report and files."""

    name: str
    out_dir: Path
    budget: Budget
    summary: RunSummary
    report: StudyReport
    files: list[Path]
    wall_s: float


def study_names() -> list[str]:
    """Every study name."""
    return list(STUDY_MODULES)


def get_study(name: str) -> Study:
    """The study called ``name``."""
    if name not in STUDY_MODULES:
        raise AoiOptError(f"unknown study {name!r}; allowed: {', '.join(STUDY_MODULES)}")
    module = importlib.import_module(STUDY_MODULES[name])
    return module.STUDIES[name]


def quick_note(budget: Budget) -> str:
    return f"QUICK RUN: reduced budgets ({budget.describe()}); not the paper's budgets"


def run_study(
    name: str,
    options: StudyOptions | None = None,
    out_dir: str | Path | None = None,
    executor: str = "local",
    jobs: int | None = None,
    address: str | None = None,
    progress: bool = True,
    retry_failed: bool = True,
    report_only: bool = False,
    keep_policies: bool = False,
    only: Sequence[str] = (),
    log=None,
) -> StudyOutcome:
    """Run study ``name`` (its missing cells), then write its CSV, JSON, figures and report.

    Parameters
    ----------
    name : str
        One of :func:`study_names`.
    options : StudyOptions, optional
    out_dir : path, optional
        Default ``runs/NAME``.
    executor, jobs, address
        See :func:`studies.runner.make_executor`.
    progress : bool
        Progress bar over cells.
    retry_failed : bool
        Rerun cells whose earlier record failed.
    report_only : bool
        Run no cell; report on the records already in ``out_dir``.
    keep_policies : bool
        Keep the final networks of each learner cell that runs under ``out_dir/policies/``
        (:func:`studies.runner.kept_policy_path`), for scoring them again later; the cells'
        keys and records are the same either way.
    only : sequence of str
        Key patterns (``"co-marl/*/s1"``): run only the matching cells
        (:func:`studies.runner.select_cells`); the report covers every finished cell.
    """
    t0 = time.perf_counter()
    options = options or StudyOptions()
    study = get_study(name)
    budget = study.budget(options)
    cells = study.cells(budget)
    select_cells(cells, only)  # a pattern that matches no cell is refused before any runs
    if isinstance(budget, LearnerBudget):  # so is an episodes_for pattern, over learner cells
        budget.check_episodes_for(c.key for c in cells if c.task == "learner")
    out = Path(out_dir) if out_dir is not None else Path("runs") / name
    with study_lock(out):  # one study per folder: a second is refused at once
        return _run_locked(
            name, options, study, budget, cells, out, executor, jobs, address, progress,
            retry_failed, report_only, keep_policies, only, log, t0,
        )  # fmt: skip


def _run_locked(
    name, options, study, budget, cells, out, executor, jobs, address, progress, retry_failed,
    report_only, keep_policies, only, log, t0,
) -> StudyOutcome:  # fmt: skip
    """:func:`run_study` once the folder's lock is held."""
    meta = {
        "study": name,
        "quick": options.quick,
        "budget": budget.to_dict(),
        "n_cells": len(cells),
        "command_line": sys.argv,
    }
    if report_only:
        # Collect first: a refused report must leave the folder's study.json as it was.
        summary = run_cells(
            cells, out, executor=_NoRun(), progress=False, retry_failed=False, log=log
        )
        if not summary.records:
            raise AoiOptError(
                f"--report-only: no finished cell of this study under {out}/cells; run it first"
            )
        _write_study_meta(out, meta, cells)
    else:
        _write_study_meta(out, meta, cells)  # before the cells: a stopped run keeps it
        summary = run_cells(
            cells,
            out,
            executor=make_executor(executor, jobs, address, keep_policies=keep_policies),
            progress=progress,
            retry_failed=retry_failed,
            log=log,
            only=only,
        )
    records = summary.records
    files = [
        write_cells_csv(records, out / "cells.csv"),
        write_cells_json(records, out / "cells.json", jsonable(meta)),
    ]
    report = study.report(records, budget, out, options.quick)
    header = [f"# {name}", ""]
    if options.quick:
        header += [f"> **{quick_note(budget)}.**", ""]
    header += [
        f"aoi-opt {__version__}; {len(records)} of {len(cells)} cells finished"
        f" ({len(summary.failed)} failed); budget: {budget.describe()}.",
        "",
    ]
    if report.checks:
        header += ["**Sanity checks failed:**", ""] + [f"- {c}" for c in report.checks] + [""]
    md = "\n".join(header) + "\n" + report.markdown.rstrip() + "\n"
    atomic_write_bytes(out / "results.md", md.encode())
    files += [out / "results.md", *report.files]
    return StudyOutcome(name, out, budget, summary, report, files, time.perf_counter() - t0)


def _write_study_meta(out: Path, meta: dict, cells: list[Cell]) -> None:
    """``study.json``: the study, its budget, the package version and the cell keys."""
    write_json_atomic(
        out / "study.json",
        {
            "format": "aoi-opt/study-meta",
            "version": 1,
            "aoi_opt_version": __version__,
            **jsonable(meta),
            "cells": [c.key for c in cells],
        },
    )


class _NoRun:
    """Executor that runs nothing (``report_only``)."""

    name = "none"

    def run(self, cells, cell_dir):
        return iter(())
