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


#: Each backend's realisation of the task: a number raised whenever a change to the backend changes
#: what runs on it measure (its physics, control or picture), so results of the old and the new
#: code are never mixed. A run records it (config.json ``backend_realisation``; a run without it
#: was made by realisation 1); ``table`` leaves out, and ``run`` refuses to resume or skip, a run
#: of an older realisation.
#:
#: - mujoco 2 (session 16): a null-space posture spring holds the arm's redundant joint
#:   (backends/mujoco_posture.py), so a state's picture no longer depends on the hand's route.
REALISATIONS: dict[str, int] = {"mujoco": 2, "pybullet": 1, "robosuite": 1}
#: What a run made before realisations were recorded was made by.
FIRST_REALISATION = 1


def realisation(name: str) -> int:
    """The current realisation of backend ``name`` (see REALISATIONS)."""
    if name not in REALISATIONS:
        raise ValueError(f"unknown backend {name!r}; allowed: {', '.join(BACKENDS)}")
    return REALISATIONS[name]


def stored_realisation(config: dict) -> int:
    """The realisation a run's config.json says it was made by."""
    return int(config.get("backend_realisation", FIRST_REALISATION))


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
