"""``python -m studies NAME [options]``: the same as ``aoi-opt study NAME [options]``.

Useful where the ``aoi_opt.commands`` entry point is not installed (a source checkout).
"""

from __future__ import annotations

import sys
from importlib.metadata import entry_points

from aoi_opt import cli

from .cli import STUDY


def main(argv=None) -> int:
    """Run ``aoi-opt study`` with ``argv`` (default: ``sys.argv[1:]``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    installed = {ep.name for ep in entry_points(group=cli.COMMAND_GROUP)}
    if "study" not in installed and not any(c.name == "study" for c in cli.BUILTIN_COMMANDS):
        cli.BUILTIN_COMMANDS = (*cli.BUILTIN_COMMANDS, STUDY)
    return cli.main(["study", *argv])


if __name__ == "__main__":
    sys.exit(main())
