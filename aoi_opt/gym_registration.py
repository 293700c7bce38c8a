"""Registration of ``aoi_opt/UAVSwarm-v1`` with gymnasium, without importing gymnasium early.

``import aoi_opt`` must stay fast, and gymnasium (and, behind the environments, PettingZoo)
costs most of a second to import. So :func:`register_when_imported` registers the id at once
where gymnasium is already imported, and otherwise the moment gymnasium is: a one-shot import
hook runs :func:`register_envs` right after gymnasium's own module has run. The registration
names its entry points as strings, so the environment modules load only in
``gymnasium.make``.
"""

from __future__ import annotations

import importlib.abc
import sys

__all__ = ["ENV_ID", "register_envs", "register_when_imported"]

#: Gymnasium id of :class:`~aoi_opt.envs.swarm_env.UAVSwarmEnv` (namespace ``aoi_opt``,
#: version 1; v0 had 2-D spaces).
ENV_ID = "aoi_opt/UAVSwarm-v1"


def register_envs() -> None:
    """Register :data:`ENV_ID` with gymnasium (once; calling again does nothing).

    No ``max_episode_steps`` is given: the environment truncates itself after ``horizon``
    frames, which depends on the scenario passed to ``gymnasium.make``.
    """
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="aoi_opt.envs.swarm_env:UAVSwarmEnv",
            vector_entry_point="aoi_opt.envs.vector:UAVSwarmVectorEnv",
        )


class _Loader(importlib.abc.Loader):
    """gymnasium's own loader, and then :func:`register_envs` once its module has run."""

    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        self._loader.exec_module(module)
        _unhook()
        register_envs()

    def __getattr__(self, name):  # resources, source and the rest: gymnasium's loader
        return getattr(self._loader, name)


class _Hook(importlib.abc.MetaPathFinder):
    """Finds gymnasium as the other finders do and wraps its loader; it leaves
    ``sys.meta_path`` once gymnasium has loaded (a mere ``importlib.util.find_spec``, as
    libraries probe for gymnasium, loads nothing and keeps it)."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        for finder in sys.meta_path:  # the finders that would have found it without this hook
            if isinstance(finder, _Hook):
                continue
            spec = getattr(finder, "find_spec", lambda *a: None)(name, path, target)
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _Loader(spec.loader)
                return spec
        return None


def _unhook() -> None:
    sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _Hook)]


def register_when_imported() -> None:
    """Register :data:`ENV_ID` now if gymnasium is imported, else when it is."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _Hook) for f in sys.meta_path):
        sys.meta_path.insert(0, _Hook())
