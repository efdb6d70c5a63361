"""A run's configuration fingerprint: which settings made it, in 12 hex digits.

Runs made by different code settings are never averaged together (``table`` keeps them apart).
The fingerprint hashes what decides a method's result besides the seed and the engine: the
method's name, its hyperparameters (config.json ``hyperparameters``, which every trainer writes
from its config dataclass, parameter counts included) and the budget the preset gives it. It
does not hash the task, the backend, the seed or library versions: runs that differ only in
those are the same configuration, which is what the cross-engine comparison needs.

``config.json`` stores it (``fingerprint``); for a run made before it was stored,
:func:`fingerprint_of_config` computes it from the stored fields, so old and new runs of the
same settings agree.

A hyperparameter added to a method after runs were made (``ADDED_LATER``) is left out of the hash
while it holds the value the code had before it existed, so adding an option does not split the
runs of unchanged settings; set to anything else, it is hashed as any other.
"""

from __future__ import annotations

import hashlib
import json

from ifig_bench.experiment.presets import PRESETS, upgrade_preset_dict
from ifig_bench.methods import METHODS

#: Hex digits kept of the SHA-256.
FINGERPRINT_LENGTH = 12


#: Method -> hyperparameters added after its runs were made: the path into ``hyperparameters``
#: and the value that means "as before it existed".
ADDED_LATER: dict[str, dict[tuple[str, ...], object]] = {
    "ifig": {("vae", "object_weight"): 1.0,  # session 14 (VAEConfig.object_weight)
             ("vae", "encoder_readout"): "paper"},  # session 17 (VAEConfig.encoder_readout)
    # session 23 (GTFlatConfig.instruction_relabel_fraction), session 32 (GTFlatConfig.demonstrations)
    "gt-flat": {("instruction_relabel_fraction",): 0.0, ("demonstrations",): 0, ("demonstration_bc",): 0.0},
    "gt-flat-goal": {("instruction_relabel_fraction",): 0.0, ("demonstrations",): 0, ("demonstration_bc",): 0.0},
    "gt-flat-400": {("demonstrations",): 0, ("demonstration_bc",): 0.0},
    "gt-flat-relabel": {("demonstrations",): 0, ("demonstration_bc",): 0.0},
    # session 33 (PixelFlatConfig.demonstrations, demonstration_bc), session 34 (PixelFlatConfig.image_shift)
    "pixel-flat": {("demonstrations",): 0, ("demonstration_bc",): 0.0, ("image_shift",): 0},
    "pixel-flat-demo-bc": {("image_shift",): 0},
}


def without_added_defaults(method: str, hyperparameters: dict) -> dict:
    """``hyperparameters`` as JSON stores them, less the ``ADDED_LATER`` fields that hold their
    old value: what a run made before such a field existed and one made after agree on."""
    out = json.loads(json.dumps(hyperparameters, default=str))  # a deep copy, as JSON stores it
    for path, default in ADDED_LATER.get(method, {}).items():
        parent = out
        for key in path[:-1]:
            parent = parent.get(key) if isinstance(parent, dict) else None
        if isinstance(parent, dict) and path[-1] in parent and parent[path[-1]] == default:
            del parent[path[-1]]
    return out


def configuration_fingerprint(method: str, hyperparameters: dict, budget: dict | None) -> str:
    """The fingerprint of ``method`` run with ``hyperparameters`` on ``budget`` (as JSON stores
    them; ``ADDED_LATER`` fields at their old value left out)."""
    canonical = json.dumps({"method": method, "hyperparameters": without_added_defaults(method, hyperparameters),
                            "budget": budget},
                           sort_keys=True, default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()[:FINGERPRINT_LENGTH]


def budget_entry(method: str, preset: dict, task: str | None = None) -> dict | None:
    """The stored preset's budget for ``method`` on ``task`` (``Method.budget_key_in``), as JSON
    stores it."""
    budgets = upgrade_preset_dict(preset).get("budgets", {})
    key = METHODS[method].budget_key_in(budgets, task) if method in METHODS else method
    return budgets.get(key)


def fingerprint_of_config(config: dict) -> str | None:
    """The fingerprint a run's config.json records, or the one its stored settings give (runs made
    before fingerprints were stored); None for an empty or unreadable config."""
    if config.get("fingerprint"):
        return str(config["fingerprint"])
    if "method" not in config:
        return None
    return configuration_fingerprint(config["method"], config.get("hyperparameters", {}),
                                     budget_entry(config["method"], config.get("preset", {}), config.get("task")))


def current_fingerprint(method: str, task: str, preset_name: str | None) -> str | None:
    """The fingerprint a run of ``method`` on ``task`` under the preset named ``preset_name`` would
    record if made now, with the method's registered configuration (runner.resolved_config's); None
    for a method or preset this code does not know. ``table`` uses it to tell a superseded
    configuration from the current one."""
    if method not in METHODS or preset_name not in PRESETS:
        return None
    as_json = lambda value: json.loads(json.dumps(value))  # noqa: E731 - as config.json stores it
    return fingerprint_of_config({"method": method, "task": task,
                                  "hyperparameters": as_json(METHODS[method].trainer().hyperparameters()),
                                  "preset": as_json(PRESETS[preset_name].to_dict())})
