"""The check of a ``python -m studies.X`` tool's usage errors (:class:`aoi_opt.cli.OneLineParser`),
shared by those tools' tests: ``from usage_errors import assert_usage_error``."""

from __future__ import annotations

import pytest


def assert_usage_error(main, argv: list[str], tool: str, needle: str, capsys) -> None:
    """``main(argv)`` stops with SystemExit(2) and one stderr line, ``"<tool>: error: ..."``,
    that holds ``needle``."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{tool}: error:"), err
    assert needle in err[0], err
