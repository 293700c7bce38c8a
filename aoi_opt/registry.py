"""Registry of named policies, filled from the ``aoi_opt.policies`` entry-point group.

``aoi_opt`` must not import ``baselines`` or ``rl``; they plug their policies in by entry
points declared in ``pyproject.toml``, and the CLI and the conformance tests list them here.
A factory takes the instance and keyword options and returns a :class:`~aoi_opt.policy.Policy`.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from .errors import AoiOptError

__all__ = ["policy_names", "make_policy"]


def _entries() -> dict[str, object]:
    return {ep.name: ep for ep in entry_points(group="aoi_opt.policies")}


def policy_names() -> list[str]:
    """Names of every registered policy, sorted."""
    return sorted(_entries())


def make_policy(name: str, instance, **options):
    """Build the policy registered as ``name`` for ``instance``."""
    entries = _entries()
    if name not in entries:
        raise AoiOptError(f"unknown policy {name!r}; allowed: {', '.join(sorted(entries))}")
    factory = entries[name].load()
    try:
        return factory(instance, **options)
    except (TypeError, ValueError, OverflowError) as exc:
        if not options:  # no option to blame: a bug, or the instance's own error
            raise
        given = ", ".join(f"{k}={v!r}" for k, v in options.items())
        raise AoiOptError(f"policy {name!r} rejects its option(s) {given}: {exc}") from None
