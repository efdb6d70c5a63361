"""The extra_info every engine benchmark carries, so a JSON result explains itself."""

from __future__ import annotations

from tasks import spec


def engine_extra_info(backend, subject: str, operation: str, *, env_steps: int = 0, frames: int = 0,
                      sim_seconds: float = 0.0) -> dict:
    """extra_info for a benchmark on ``backend`` (any object with describe())."""
    info = backend.describe()
    return {
        "subject": subject,
        "operation": operation,
        "engine": backend.name,
        "engine_version": info.get("version"),
        "dt": info.get("dt"),
        "substeps": info.get("substeps"),
        "sim_seconds_per_call": sim_seconds,
        "env_steps_per_call": env_steps,
        "frames_per_call": frames,
        "image_size": f"{spec.CAMERA.width}x{spec.CAMERA.height}" if frames else None,
        "render": info.get("render") if frames else None,
    }
