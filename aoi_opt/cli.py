"""The ``aoi-opt`` command line.

Commands
--------
``aoi-opt scenario``
    Print the resolved scenario as TOML (it reads back with ``--scenario FILE.toml``), with the
    derived cluster size D_c and cluster count C as comments.
``aoi-opt instance --out FILE``
    Realise a scenario with ``--seed`` and write the instance file; with ``--device-file``
    the devices (and clusters, start cells) come from a CSV or JSON file.
``aoi-opt simulate --policy NAME``
    Score a registered policy on P1 over N episodes: a table, or JSON with ``--json``.
``aoi-opt evaluate-plan INSTANCE PLAN``
    Replay a plan file on an instance file and print its exact P1 score.

Every :class:`~aoi_opt.scenario.Scenario` field is a flag generated from the dataclass
(``--uavs 3``, ``--no-fly "[[7,7]]"``, ``--duplex half``), and ``--set FIELD=VALUE`` does the
same by name; both apply over ``--scenario`` (a preset name or a TOML file), in command-line
order, the last one winning.

Bad input prints one line ``aoi-opt: error: <message>`` on stderr and exits with status 2;
Ctrl-C exits with status 130.

Adding a command
----------------
A command is a :class:`Command`: a name, a one-line help, ``add_arguments(parser)`` and
``run(args) -> int | None``. The built-in ones are listed in :data:`BUILTIN_COMMANDS`.
Packages that ``aoi_opt`` must not import (``baselines``, ``rl``, ``studies``) add theirs
through the entry-point group ``aoi_opt.commands`` in ``pyproject.toml``::

    [project.entry-points."aoi_opt.commands"]
    solve = "baselines.cli:SOLVE"          # a Command (its .name is ignored; the key names it)

The object may also be a module or any object with ``add_arguments`` and ``run`` attributes;
its help is then its ``help`` attribute or the first line of its docstring. A plugin command
reuses :func:`add_instance_arguments` / :func:`instance_from_args` (or the scenario pair) and
:func:`positive_int`, and raises :class:`~aoi_opt.errors.AoiOptError` for bad input. Only the
command being run is imported (all of them for ``aoi-opt --help``), so a plugin module may
import torch at its top; a plugin that fails to import is reported in one line when it is run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from . import __version__
from .errors import AoiOptError
from .instance import Instance, make_instance
from .scenario import Scenario

__all__ = [
    "main",
    "build_parser",
    "Command",
    "BUILTIN_COMMANDS",
    "COMMAND_GROUP",
    "add_scenario_arguments",
    "add_instance_arguments",
    "scenario_from_args",
    "instance_from_args",
    "positive_int",
    "nonnegative_int",
    "OneLineParser",
    "output_path",
    "add_policy_arguments",
    "key_values",
    "check_not_an_input",
    "print_json",
    "add_episode_arguments",
    "policy_options",
]

PROG = "aoi-opt"
COMMAND_GROUP = "aoi_opt.commands"


# ---------------------------------------------------------------------- command table
@dataclass(frozen=True)
class Command:
    """One ``aoi-opt`` subcommand.

    Attributes
    ----------
    name : str
        What the user types (``aoi-opt NAME``).
    help : str
        One line for ``aoi-opt --help``.
    add_arguments : callable
        ``add_arguments(parser)`` adds the command's options to its own parser.
    run : callable
        ``run(args)`` does the work; returns the exit status (None means 0). Bad input raises
        :class:`~aoi_opt.errors.AoiOptError`.
    description : str or None
        Longer text for ``aoi-opt NAME --help`` (default: ``help``).
    """

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int | None]
    description: str | None = None


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and a hint, exit status 2.

    ``tool`` names who speaks at the start of that line (default ``aoi-opt``; a
    ``python -m studies.X`` tool gives its own name). Subcommand parsers inherit the class.
    """

    def __init__(self, *args, tool: str = PROG, **kwargs):
        kwargs.setdefault("allow_abbrev", False)  # a new option must never change an old one
        super().__init__(*args, **kwargs)
        self.tool = tool

    def error(self, message: str):
        self.exit(2, f"{self.tool}: error: {_one_line(message)} (try '{self.prog} --help')\n")


# ---------------------------------------------------------------------- argument types
def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _int_at_least(text, 0)


def output_path(text: str) -> str:
    """argparse type: a file or folder to write; an empty path (``--out ''``) is refused."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path names no file; give one")
    return text


def check_not_an_input(out: str | os.PathLike, option: str, *inputs) -> None:
    """Refuse an output path that names one of the command's input files.

    Raises
    ------
    AoiOptError
        If ``out`` and an input are the same file (or resolve to the same path).
    """
    for given in inputs:
        if given is None:
            continue
        same = os.path.realpath(out) == os.path.realpath(given)
        if not same and os.path.exists(out) and os.path.exists(given):
            same = os.path.samefile(out, given)
        if same:
            raise AoiOptError(f"{option}: {out} is an input of this command; write elsewhere")


def _int_at_least(text: str, lo: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < lo:
        raise argparse.ArgumentTypeError(f"got {value}; must be >= {lo}")
    return value


# ---------------------------------------------------------------------- scenario flags
_METAVARS = {"int": "N", "float": "X", "str": "TEXT"}


class _Override(argparse.Action):
    """Append ``(field, text)`` to ``args.scenario_overrides``, in command-line order.

    With ``field=None`` the value is ``FIELD=VALUE`` (``--set``).
    """

    def __init__(self, option_strings, dest, field=None, **kwargs):
        self.field = field
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        if self.field is not None:
            name, text = self.field, values
        else:
            name, sep, text = values.partition("=")
            if not sep or not name.strip():
                raise argparse.ArgumentError(self, f"expected FIELD=VALUE, got {values!r}")
            name = name.strip().replace("-", "_")
        items = list(getattr(namespace, self.dest, None) or [])
        items.append((name, text))
        setattr(namespace, self.dest, items)


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--scenario``, ``--set`` and one flag per :class:`Scenario` field to ``parser``.

    The flags are generated from ``dataclasses.fields(Scenario)``: field ``no_fly`` becomes
    ``--no-fly``, with the field's doc as help. Values are kept as text and parsed by
    :func:`scenario_from_args`, so that a bad value is reported with the field's own message.
    """
    group = parser.add_argument_group(
        "scenario", "a preset or TOML file, then field overrides in command-line order"
    )
    group.add_argument(
        "--scenario",
        metavar="NAME|FILE.toml",
        default=None,
        help="preset (paper, small, tiny) or TOML file of field values (default: paper)",
    )
    group.add_argument(
        "--set",
        action=_Override,
        dest="scenario_overrides",
        metavar="FIELD=VALUE",
        help="set any scenario field by name (repeatable)",
    )
    docs = Scenario.field_docs()
    paper = Scenario().to_dict()
    fields = parser.add_argument_group("scenario fields (override --scenario)")
    for f in dataclasses.fields(Scenario):
        fields.add_argument(
            "--" + f.name.replace("_", "-"),
            action=_Override,
            field=f.name,
            dest="scenario_overrides",
            metavar=_METAVARS.get(str(f.type), "JSON"),
            help=f"{docs[f.name]} (paper: {_toml_value(paper[f.name]) if paper.get(f.name) is not None else 'none'})",
        )
    parser.set_defaults(scenario_overrides=None)


def add_instance_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--instance FILE``, ``--seed N`` and the scenario arguments to ``parser``."""
    group = parser.add_argument_group("instance", "an instance file, or a scenario and a seed")
    group.add_argument(
        "--instance", metavar="FILE", default=None, help="instance file (aoi-opt instance --out)"
    )
    group.add_argument(
        "--seed",
        type=nonnegative_int,
        metavar="N",
        default=None,
        help="instance seed for device positions, clusters and start cells (default: 0)",
    )
    add_scenario_arguments(parser)


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario that ``--scenario`` and the field overrides name.

    Raises
    ------
    ScenarioError
        Naming the field whose value is unknown, unparsable or out of range.
    """
    overrides: dict[str, Any] = {}
    for name, text in getattr(args, "scenario_overrides", None) or []:
        overrides[name] = Scenario.parse_field(name, text)
    return Scenario.resolve(getattr(args, "scenario", None) or "paper", **overrides)


def instance_from_args(args: argparse.Namespace) -> Instance:
    """The instance of ``--instance FILE``, else of the scenario arguments and ``--seed``.

    Raises
    ------
    AoiOptError
        If ``--instance`` is combined with scenario arguments or ``--seed``, or the file is
        malformed (:class:`~aoi_opt.errors.InstanceFileError`), or the scenario is bad.
    """
    path = getattr(args, "instance", None)
    seed = getattr(args, "seed", None)
    if path is None:
        return make_instance(scenario_from_args(args), seed=0 if seed is None else seed)
    given = [
        flag
        for flag, used in (
            ("--scenario", getattr(args, "scenario", None) is not None),
            ("--seed", seed is not None),
            ("scenario field flags", bool(getattr(args, "scenario_overrides", None))),
        )
        if used
    ]
    if given:
        raise AoiOptError(
            f"--instance fixes the scenario and the seed; drop {', '.join(given)} or --instance"
        )
    return Instance.load(path)


# ---------------------------------------------------------------------- output helpers
def add_episode_arguments(
    parser,
    episodes: str = "episodes",
    seed: str = "seed of the policy's generator",
    batch: bool = True,
) -> None:
    """Add ``--episodes N`` (default 100), ``--batch-size B`` (default 1024, unless ``batch``
    is False) and ``--policy-seed S`` (default 0), with ``episodes`` and ``seed`` as their help."""
    parser.add_argument(
        "--episodes", type=positive_int, default=100, metavar="N", help=f"{episodes} (default: 100)"
    )
    if batch:
        parser.add_argument(
            "--batch-size",
            type=positive_int,
            default=1024,
            metavar="B",
            help="episodes simulated at once (default: 1024)",
        )
    parser.add_argument(
        "--policy-seed", type=nonnegative_int, default=0, metavar="S", help=f"{seed} (default: 0)"
    )


def print_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout; non-finite floats become ``null``."""
    print(json.dumps(_finite(obj), indent=2))


def _finite(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _g(x: float) -> str:
    from .results import fmt

    return fmt(x)  # 10 significant digits: two results compare at 1e-6


def _pm(x: float, ci: float) -> str:
    return f"{_g(x)} ± {_g(ci)}"


def _table(rows: Iterable[tuple[str, str]]) -> str:
    rows = list(rows)
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return json.dumps(value)  # int, str, lists of numbers: JSON reads as TOML


def _summary(inst: Instance) -> str:
    s = inst.scenario
    return (
        f"grid {s.grid_x}x{s.grid_y}, D={s.devices}, U={s.uavs}, C={s.n_clusters},"
        f" D_c={s.cluster_size}, seed={inst.seed}, digest {inst.digest}"
    )


# ---------------------------------------------------------------------- built-in commands
def _scenario_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print JSON instead of TOML")
    add_scenario_arguments(p)


def _scenario_run(args: argparse.Namespace) -> int:
    s = scenario_from_args(args)
    if args.json:
        print_json({**s.to_dict(), "cluster_size": s.cluster_size, "n_clusters": s.n_clusters})
        return 0
    n = len(args.scenario_overrides or [])
    lines = [
        f"# {args.scenario or 'paper'} with {n} override(s); reads back as --scenario FILE.toml"
    ]
    for name, value in s.to_dict().items():
        if value is None:
            lines.append(f"# {name} = none  ({Scenario.field_docs()[name]})")
        else:
            lines.append(f"{name} = {_toml_value(value)}")
    lines.append(f"# cluster_size (D_c) = {s.cluster_size}")
    lines.append(f"# n_clusters (C) = {s.n_clusters}")
    print("\n".join(lines))
    return 0


def _instance_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out",
        metavar="FILE",
        type=output_path,
        required=True,
        help="instance file to write (JSON)",
    )
    p.add_argument(
        "--device-file",
        metavar="FILE",
        default=None,
        help="device positions (CSV columns x, y[, cluster], or JSON; see aoi_opt.devices)"
        " instead of drawing them; --devices N stays the count of drawn ones",
    )
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        metavar="N",
        default=0,
        help="seed for device positions, clusters and start cells (default: 0)",
    )
    add_scenario_arguments(p)


def _instance_run(args: argparse.Namespace) -> int:
    check_not_an_input(args.out, "--out", args.scenario if args.scenario else None)
    if args.device_file is not None:
        inst = _instance_from_device_file(args)
    else:
        inst = make_instance(scenario_from_args(args), seed=args.seed)
    try:
        inst.save(args.out)
    except OSError as exc:
        raise AoiOptError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    print(f"wrote {args.out}: {_summary(inst)}")
    return 0


def _instance_from_device_file(args: argparse.Namespace) -> Instance:
    """The instance of ``--device-file``; a flag that contradicts the file is refused."""
    from .devices import instance_from_device_file, read_device_file

    got = read_device_file(args.device_file)
    given = {name: Scenario.parse_field(name, text) for name, text in args.scenario_overrides or []}
    file_fields = {**got.scenario_fields, "devices": len(got.devices)}
    for name, value in given.items():
        if name in file_fields and file_fields[name] != value:
            raise AoiOptError(
                f"--{name.replace('_', '-')} {value!r} contradicts {args.device_file}, which gives"
                f" {name} = {file_fields[name]!r}; drop one"
            )
    return instance_from_device_file(args.device_file, scenario_from_args(args), seed=args.seed)


def _simulate_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("policy")
    add_policy_arguments(g)
    add_episode_arguments(g)
    g.add_argument("--json", action="store_true", help="print one JSON object")
    g.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: on when stderr is a terminal and no --json)",
    )
    add_instance_arguments(p)


def add_policy_arguments(g, option_flag: str = "--policy-option", factories: bool = False) -> None:
    """``--policy NAME`` and the repeatable ``KEY=VALUE`` option of its factory (read by
    :func:`policy_options`), for ``simulate`` and ``bench``; ``factories``: NAME may also be
    ``module:factory``."""
    from .registry import policy_names

    names = ", ".join(policy_names())
    g.add_argument(
        "--policy",
        required=True,
        metavar="NAME",
        help=f"registered policy ({names}) or module:factory"
        if factories
        else f"registered policy: {names}",
    )
    g.add_argument(
        option_flag,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="keyword option of the policy factory (repeatable); VALUE is read as JSON, else text",
    )


def key_values(items: Sequence[str], flag: str) -> list[tuple[str, Any]]:
    """The ``KEY=VALUE`` items of a repeatable ``flag`` as ``(key, value)`` pairs in order,
    VALUE read as JSON, else kept as text; an item without ``=`` or key is an error naming
    ``flag``."""
    out = []
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise AoiOptError(f"{flag}: expected KEY=VALUE, got {item!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        out.append((key.strip(), value))
    return out


def policy_options(items: Sequence[str], flag: str = "--policy-option") -> dict[str, Any]:
    """The policy factory's keyword options from ``KEY=VALUE`` items (:func:`key_values`)."""
    return dict(key_values(items, flag))


def _simulate_run(args: argparse.Namespace) -> int:
    from .policy import evaluate_policy
    from .registry import make_policy

    inst = instance_from_args(args)
    options = policy_options(args.policy_option)
    policy = make_policy(args.policy, inst, **options)  # a bad option: one line naming it
    progress = args.progress
    if progress is None:
        progress = not args.json and sys.stderr.isatty()
    score = evaluate_policy(
        policy,
        inst,
        episodes=args.episodes,
        batch_size=args.batch_size,
        seed=args.policy_seed,
        progress=progress,
    )
    if args.json:
        from .results import make_record, policy_score_fields

        print_json(
            make_record(
                "simulate",
                **policy_score_fields(score),
                batch_size=args.batch_size,
                policy_seed=args.policy_seed,
                policy_options=options,
                instance_seed=inst.seed,
                instance_digest=inst.digest,
                scenario=inst.scenario.to_dict(),
            )
        )
        return 0
    print(
        _table(
            [
                ("policy", score.name),
                ("instance", _summary(inst)),
                (
                    "episodes",
                    f"{score.episodes} (batch {args.batch_size}, seed {args.policy_seed})",
                ),
                ("P1 objective", f"{_pm(score.objective, score.objective_ci)}  (95% CI)"),
                ("average AoI", f"{_pm(score.average_aoi, score.average_aoi_ci)}  (95% CI)"),
                ("mean power term", _g(score.power_term)),
                ("illegal moves", str(score.illegal_moves)),
            ]
        )
    )
    return 0


def _evaluate_plan_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("instance", metavar="INSTANCE", help="instance file")
    p.add_argument("plan", metavar="PLAN", help="plan file")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _evaluate_plan_run(args: argparse.Namespace) -> int:
    from .plan import Plan, evaluate_plan

    inst = Instance.load(args.instance)
    plan = Plan.load(args.plan)
    score = evaluate_plan(inst, plan)
    if args.json:
        from .results import make_record, plan_score_fields

        print_json(
            make_record(
                "evaluate-plan",
                **plan_score_fields(score),
                instance_digest=inst.digest,
                plan_meta=plan.meta,
            )
        )
        return 0
    print(
        _table(
            [
                ("P1 objective", _g(score.objective)),
                ("average AoI", _g(score.average_aoi)),
                ("mean power term", _g(score.mean_power_term)),
                ("frames x UAVs", f"{plan.horizon} x {plan.n_uavs}"),
                ("instance", _summary(inst)),
            ]
        )
    )
    return 0


BUILTIN_COMMANDS: tuple[Command, ...] = (
    Command(
        "scenario",
        "print the resolved scenario (TOML) with D_c and C",
        _scenario_arguments,
        _scenario_run,
    ),
    Command(
        "instance",
        "realise a scenario with a seed and write the instance file",
        _instance_arguments,
        _instance_run,
    ),
    Command(
        "simulate",
        "score a registered policy on P1 over N episodes",
        _simulate_arguments,
        _simulate_run,
    ),
    Command(
        "evaluate-plan",
        "replay a plan file on an instance file and print its P1 score",
        _evaluate_plan_arguments,
        _evaluate_plan_run,
    ),
)


# ---------------------------------------------------------------------- plugins and parser
def _command_entry_points() -> list:
    """Entry points of group :data:`COMMAND_GROUP`, sorted by name."""
    return sorted(entry_points(group=COMMAND_GROUP), key=lambda ep: ep.name)


def _load_plugin(ep) -> Command:
    obj = ep.load()
    if isinstance(obj, Command):
        return dataclasses.replace(obj, name=ep.name)
    if not (callable(getattr(obj, "add_arguments", None)) and callable(getattr(obj, "run", None))):
        raise TypeError(f"{obj!r} lacks add_arguments() or run()")
    doc = (getattr(obj, "__doc__", None) or "").strip()
    help_text = getattr(obj, "help", None)
    if not isinstance(help_text, str):
        help_text = doc.splitlines()[0] if doc else ""
    description = getattr(obj, "description", None)
    if not isinstance(description, str):
        description = doc or None
    return Command(ep.name, help_text, obj.add_arguments, obj.run, description)


def _broken(name: str, value: str, exc: BaseException) -> Command:
    message = f"command {name!r} could not be loaded from {value}: {type(exc).__name__}: {exc}"

    def run(args):
        raise AoiOptError(message)

    def add_arguments(p):
        p.set_defaults(_any_arguments=True)  # report the load error, whatever follows

    return Command(name, "(unavailable: could not be loaded)", add_arguments, run)


def _selected_command(argv: Sequence[str]) -> str | None:
    """The command word of ``argv`` (the top-level parser has no option taking a value)."""
    for token in argv:
        if token == "--":
            return None
        if not token.startswith("-"):
            return token
    return None


def build_parser(
    selected: str | None = None, extra_commands: Sequence[Command] = ()
) -> argparse.ArgumentParser:
    """The full ``aoi-opt`` parser.

    Parameters
    ----------
    selected : str or None
        The command about to run: plugin commands other than this one are listed by name
        without being imported. None imports them all (for the help listing).
    extra_commands : sequence of Command
        Commands to offer besides the built-in and installed ones (a source checkout's
        ``python -m studies``); an installed entry point of the same name wins.
    """
    parser = OneLineParser(
        prog=PROG,
        description="Age-of-Information minimisation for a UAV swarm (see 'aoi-opt CMD --help').",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    sub.required = True
    commands = list(BUILTIN_COMMANDS)
    builtin = {c.name for c in commands}
    unloaded = []
    for ep in _command_entry_points():
        if ep.name in builtin:
            raise AoiOptError(
                f"command {ep.name!r} is built in; entry point {ep.value} in group"
                f" {COMMAND_GROUP!r} must take another name"
            )
        if selected is not None and selected != ep.name:
            unloaded.append(ep)
            continue
        try:
            commands.append(_load_plugin(ep))
        except Exception as exc:  # a broken plugin must not break the other commands
            commands.append(_broken(ep.name, ep.value, exc))
    known = {c.name for c in commands} | {ep.name for ep in unloaded}
    commands += [c for c in extra_commands if c.name not in known]
    for cmd in commands:
        p = sub.add_parser(
            cmd.name,
            help=cmd.help,
            description=cmd.description or cmd.help,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run, _parser=p)
    for ep in unloaded:  # named, so that a typo's message lists them, but not imported
        sub.add_parser(ep.name, help=f"(from {ep.value})")
    return parser


# ---------------------------------------------------------------------- entry point
def _one_line(message: str) -> str:
    return " ".join(part.strip() for part in str(message).splitlines() if part.strip())


def _fail(message: str) -> None:
    print(f"{PROG}: error: {_one_line(message)}", file=sys.stderr)


def main(argv: Sequence[str] | None = None, extra_commands: Sequence[Command] = ()) -> int:
    """Run ``aoi-opt`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status.

    ``extra_commands`` are offered besides the installed ones (see :func:`build_parser`).
    0 on success, 2 on bad input (one line on stderr, no traceback), 130 on Ctrl-C.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(_selected_command(argv), extra_commands)
        args, extra = parser.parse_known_args(argv)
        if extra and not getattr(
            args, "_any_arguments", False
        ):  # report on the command's own parser, so the hint names the command
            getattr(args, "_parser", parser).error(f"unrecognized arguments: {' '.join(extra)}")
        return int(args._run(args) or 0)
    except SystemExit as exc:  # --help, --version and usage errors (already printed)
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or 0
        _fail(str(exc.code))
        return 1
    except AoiOptError as exc:
        _fail(str(exc))
        return 2
    except BrokenPipeError:
        # Output piped into `head`: stop quietly; point stdout at devnull so the
        # interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:
        if exc.filename is not None:
            _fail(f"{exc.filename}: {exc.strerror or exc}")
        else:
            _fail(str(exc))
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
