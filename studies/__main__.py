"""``python -m studies NAME [options]``: the same as ``aoi-opt study NAME [options]``.

Useful where the ``aoi_opt.commands`` entry point is not installed (a source checkout): the
study command is handed to the CLI's runner, which leaves its own command table alone.
"""

from __future__ import annotations

import sys

from aoi_opt import cli

from .cli import STUDY


def main(argv=None) -> int:
    """Run ``aoi-opt study`` with ``argv`` (default: ``sys.argv[1:]``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    return cli.main(["study", *argv], extra_commands=(STUDY,))


if __name__ == "__main__":
    sys.exit(main())
