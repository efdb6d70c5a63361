"""Transfer: evaluate a policy trained on one engine on another, on the same fixed evaluation set.

A finished run ``runs/<task>/<A>/<method>/seed<k>/`` keeps its trained models; its policy is
rebuilt as the run's own evaluation rebuilds it (``trainer.make_policy``, models read from the
run directory) and scored on engine B by the same evaluation loop
(:func:`ifig_bench.experiment.runner.evaluate_run_policy`). The result goes into the source run's folder::

    transfer/<B>/evaluation.csv   one row per episode, the columns of the run's evaluation.csv
    transfer/<B>/timing.json      wall-clock, env steps, simulation / rendering / learning seconds
    transfer/<B>/metrics.json     written last: its presence means the transfer is finished

Episodes are the first ``eval_episodes`` of the task's fixed set, the number stored in the run's
config.json unless overridden; a killed transfer resumes episode by episode.

Pictures differ slightly between engines too, which matters to agents that learn from pixels:
:func:`write_image_agreement` records, per engine pair and task,
``<runs_dir>/transfer_images/<A>_to_<B>.json`` (image_agreement.py's figures).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from backends.registry import FIRST_REALISATION, available_backends, realisation, stored_realisation
from ifig_bench.experiment.presets import preset_from_dict, upgrade_preset_dict
from ifig_bench.experiment.run_dir import CONFIG_FILE, EVALUATION_FILE, METRICS_FILE
from ifig_bench.files import atomic_write_json, read_csv, read_json
from ifig_bench.methods import get_method
from tasks import spec

#: The folder of a run's transfers: ``<run>/transfer/<engine>/``.
TRANSFER_DIR = "transfer"
#: A transfer's timing file, in ``<run>/transfer/<engine>/`` beside its evaluation.csv and metrics.json.
TIMING_FILE = "timing.json"
#: Layouts of the evaluation set (its first N) rendered on both engines for the image agreement.
IMAGE_AGREEMENT_LAYOUTS = 10

#: The keys of transfer/<B>/metrics.json, in order (results.collect_transfers reads them).
METRIC_KEYS = ("task", "method", "seed", "preset", "episodes", "error_cm", "success_rate", "physics_faults",
               "trained_on", "evaluated_on", "trained_on_realisation", "evaluated_on_realisation",
               "eval_set_size", "wall_s")


def transfer_dir(run_root: Path, to_backend: str) -> Path:
    """Where the transfer of the run in ``run_root`` to ``to_backend`` is written."""
    return Path(run_root) / TRANSFER_DIR / to_backend


def image_agreement_path(runs_dir: Path, from_backend: str, to_backend: str) -> Path:
    return Path(runs_dir) / "transfer_images" / f"{from_backend}_to_{to_backend}.json"


def source_run_config(source, eval_episodes: int | None = None):
    """The RunConfig of a finished run (a RunConfig or its folder), with the preset stored in its
    config.json (not the caller's), ``eval_episodes`` overriding the stored number if given."""
    from ifig_bench.experiment.runner import RunConfig

    root = Path(source.run_dir.root if isinstance(source, RunConfig) else source)
    stored = read_json(root / CONFIG_FILE)
    if stored is None:
        raise ValueError(f"{root} holds no run (no config.json); train it first with `python -m ifig_bench run`")
    preset = _stored_preset(stored["preset"])
    if eval_episodes is not None:
        if not 0 < eval_episodes <= spec.EVAL_SET_SIZE:
            raise ValueError(f"eval_episodes must be 1..{spec.EVAL_SET_SIZE}, got {eval_episodes}")
        preset = replace(preset, eval_episodes=eval_episodes)
    # runs_dir/<task>/<backend>/<method>/seed<k>: the run's own folder names its runs directory
    config = RunConfig(stored["task"], stored["backend"], stored["method"], int(stored["seed"]), preset,
                       root.parents[3])
    if config.run_dir.root.resolve() != root.resolve():
        raise ValueError(f"{root} is not laid out as <runs_dir>/{config.task}/{config.backend}/{config.method}/"
                         f"seed{config.seed}, as its config.json says")
    return config, stored


def _stored_preset(values: dict):
    """The preset a run was made with (either config.json format). Fields and budgets added
    after the run started (a newer method's) are missing from its config.json and cannot matter
    to it: they are taken from the preset of the same name."""
    from ifig_bench.experiment.presets import PRESETS

    values = upgrade_preset_dict(values)
    defaults = PRESETS[values["name"]].to_dict() if values.get("name") in PRESETS else {"budgets": {}}
    return preset_from_dict({**defaults, **values, "budgets": {**defaults["budgets"], **values.get("budgets", {})}})


def _check_target(config, to_backend: str) -> None:
    allowed = available_backends()
    if to_backend not in allowed:
        raise ValueError(f"unknown backend {to_backend!r}; allowed: {', '.join(allowed)}")
    if to_backend == config.backend:
        others = ", ".join(b for b in allowed if b != config.backend)
        raise ValueError(f"{config.label()} was trained on {to_backend!r}: a transfer needs another engine ({others})")


def transfer_one(source, to_backend: str, *, eval_episodes: int | None = None, progress: bool = True,
                 echo=print) -> dict:
    """Evaluate the finished run ``source`` (a RunConfig or a run folder) on ``to_backend``.

    Returns the transfer's metrics (METRIC_KEYS). A finished transfer over the same number of
    episodes is not redone; one over another number is resumed or cut to it (the episode rows
    are a prefix of the fixed set either way).
    """
    import torch

    from ifig_bench.experiment.runner import TORCH_THREADS, evaluate_run_policy, same_hyperparameters

    config, stored = source_run_config(source, eval_episodes)
    _check_target(config, to_backend)
    rd = config.run_dir
    if not rd.is_done():
        raise ValueError(f"{rd.root} is not a finished run (state {rd.status().get('state')!r}); finish it with "
                         f"`python -m ifig_bench run --backend {config.backend} --resume` first")
    trainer = get_method(config.method).trainer()
    if not same_hyperparameters(stored, trainer):
        raise ValueError(f"{rd.root} was trained with other {config.method} hyperparameters than this code's: "
                         f"its policy cannot be rebuilt as it was trained")
    trained_on_realisation = stored_realisation(stored)
    if trained_on_realisation != realisation(config.backend):
        raise ValueError(f"{rd.root} was trained on realisation {trained_on_realisation} of the {config.backend} "
                         f"backend and this code is realisation {realisation(config.backend)} "
                         f"(backends/registry.py, REALISATIONS): train it again first")

    out = transfer_dir(rd.root, to_backend)
    label = f"{config.label()} -> {to_backend}"
    metrics_path = out / METRICS_FILE
    finished = read_json(metrics_path)
    if finished is not None:
        # a transfer made before the target engine changed is made again, not kept
        same_engine = finished.get("evaluated_on_realisation", FIRST_REALISATION) == realisation(to_backend)
        if finished.get("episodes") == config.preset.eval_episodes and same_engine:
            echo(f"[skip] {label}: transferred earlier ({out})")
            return finished
        metrics_path.unlink()  # about to change: the folder is unfinished until metrics.json is back

    torch.set_num_threads(TORCH_THREADS)
    echo(f"[transfer] {label}: {config.preset.eval_episodes} episodes of the fixed set")
    out.mkdir(parents=True, exist_ok=True)
    result, timing = evaluate_run_policy(config, trainer, backend=to_backend, out_dir=out, timing_name=TIMING_FILE,
                                         progress=progress, figures=False)
    atomic_write_json(out / TIMING_FILE, timing)
    summary = result.summary()
    metrics = {"task": config.task, "method": config.method, "seed": config.seed, "preset": config.preset.name,
               "episodes": summary["episodes"], "error_cm": summary["error_cm"],
               "success_rate": summary["success_rate"],
               "physics_faults": summary["physics_faults"], "trained_on": config.backend, "evaluated_on": to_backend,
               "trained_on_realisation": trained_on_realisation, "evaluated_on_realisation": realisation(to_backend),
               "eval_set_size": spec.EVAL_SET_SIZE, "wall_s": timing["wall_s"]}
    atomic_write_json(metrics_path, metrics)
    echo(f"[done] {label}: error {result.error_cm:.2f} cm, success {result.success_rate:.1f} % "
         f"over {len(result.episodes)} episodes, {timing['wall_s']:.0f} s")
    return metrics


def trained_engine_figures(run_root: Path, indices) -> dict:
    """The run's own evaluation (on the engine it was trained on) over the episodes ``indices``:
    ``episodes`` found, mean ``error_cm`` and ``success_rate`` (%), so that a transfer is compared
    on the same episodes even when the run evaluated more of them."""
    wanted = {int(i) for i in indices}
    rows = [r for r in read_csv(Path(run_root) / EVALUATION_FILE) if int(r["index"]) in wanted]
    if not rows:
        return {"episodes": 0, "error_cm": float("nan"), "success_rate": float("nan")}
    return {"episodes": len(rows), "error_cm": sum(float(r["error_cm"]) for r in rows) / len(rows),
            "success_rate": 100.0 * sum(int(r["success"]) for r in rows) / len(rows)}


def write_image_agreement(runs_dir: Path, from_backend: str, to_backend: str, task: str, echo=print) -> dict:
    """Compare the two engines' pictures of the task's first IMAGE_AGREEMENT_LAYOUTS evaluation
    layouts (image_agreement.compare_engines) into ``transfer_images/<from>_to_<to>.json``,
    once per pair and task; returns the task's entry."""
    from ifig_bench.experiment.image_agreement import compare_engines
    from tasks.evaluation_set import evaluation_set

    path = image_agreement_path(runs_dir, from_backend, to_backend)
    stored = read_json(path, default={"from": from_backend, "to": to_backend, "tasks": {}})
    if task in stored["tasks"]:
        return stored["tasks"][task]
    layouts = [episode.layout for episode in evaluation_set(task)[:IMAGE_AGREEMENT_LAYOUTS]]
    echo(f"[images] {task}: {from_backend} vs {to_backend} on {len(layouts)} evaluation layouts -> {path}")
    stored["tasks"][task] = compare_engines(from_backend, to_backend, task, layouts)
    atomic_write_json(path, stored)
    return stored["tasks"][task]
