"""Backend registry: a name maps to the module and class that realise it.

Engines are imported only when a backend is built, so ``import ifig_bench`` never pays for
all three. A fourth engine is one module in backends/ plus one line here.
"""

from __future__ import annotations

import importlib

from backends.base import Backend, BackendUnavailable

#: name -> (module, class, the pip package that provides the engine)
BACKENDS: dict[str, tuple[str, str, str]] = {
    "mujoco": ("backends.mujoco_backend", "MujocoBackend", "mujoco"),
    "pybullet": ("backends.pybullet_backend", "PybulletBackend", "pybullet"),
    "robosuite": ("backends.robosuite_backend", "RobosuiteBackend", "robosuite"),
}


def available_backends() -> list[str]:
    return list(BACKENDS)


def backend_class(name: str) -> type:
    try:
        module_name, class_name, package = BACKENDS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown backend {name!r}; allowed: {', '.join(BACKENDS)}") from None
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise BackendUnavailable(
            f"backend {name!r} needs the {package!r} package, which failed to import ({exc}); "
            f"install the project with `pip install -e .`"
        ) from exc
    return getattr(module, class_name)


def make_backend(name: str, task: str, render: bool = True) -> Backend:
    """Build backend ``name`` for ``task`` ("single" or "multi")."""
    return backend_class(name)(task=task, render=render)
