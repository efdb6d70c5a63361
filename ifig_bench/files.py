"""Atomic file writes and their readers: a reader (or a resumed run) sees the old file or the new
one, never half of one.

Every file is written to a temporary name in the same folder and moved into place with
``os.replace`` (atomic on POSIX). JSON is strict (NaN and inf become null).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Callable


def _tmp_path(path: Path) -> Path:
    # keep the suffix: some writers (SB3's save) add one if it is missing
    fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    return Path(name)


#: The process's umask, read once: mkstemp makes files 0600, and a results file should get the
#: permissions a plain open() would give it (shared runs directories, committed results).
_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_via(path, write: Callable[[Path], None]) -> None:
    """Call ``write(temp_path)``, then move the temp file onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_path(path)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path, text: str) -> None:
    atomic_write_via(path, lambda tmp: tmp.write_text(text))


def _json_default(value):
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _finite_or_none(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value


def atomic_write_json(path, payload: Any) -> None:
    """Strict JSON (NaN/inf become null) written atomically."""
    atomic_write_text(path,
                      json.dumps(_finite_or_none(payload), indent=1, default=_json_default, allow_nan=False) + "\n")


def check_writable_folder(folder, what: str, create: bool = True) -> Path:
    """Prove a file can be written in ``folder`` (made first, parents too, with ``create``): a
    ValueError naming ``what`` and the folder otherwise. For a command to check before its work."""
    folder = Path(folder)
    if not create and not folder.is_dir():
        problem = "is not a folder" if folder.exists() else "does not exist"
        raise ValueError(f"{what}: folder {str(folder)!r} {problem}; create it first or choose another path")
    try:
        if create:
            folder.mkdir(parents=True, exist_ok=True)
        tempfile.NamedTemporaryFile(dir=folder, prefix=".write-probe.").close()
    except OSError as exc:
        raise ValueError(f"{what}: cannot write in {str(folder)!r} ({exc.strerror or exc}); "
                         f"choose a folder you can write to") from None
    return folder


def check_writable_file(path, what: str, create_folder: bool = False) -> Path:
    """Prove ``path`` can be written (its folder exists, or is made with ``create_folder``, and
    takes a file): a ValueError naming ``what`` and the path otherwise."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {str(path)!r} is a folder; give a file name")
    check_writable_folder(path.parent, f"{what} {str(path)!r}", create=create_folder)
    return path


class UnreadableFile(ValueError):
    """A file that exists but cannot be read as what it should be (empty, cut short, not JSON)."""

    def __init__(self, path, problem: str, fix: str):
        self.path = Path(path)
        super().__init__(f"cannot read {str(path)!r}: {problem}; {fix}")


#: What to do about an unreadable file, unless the caller knows better (a run's files: run_dir).
UNREADABLE_FIX = "restore it from a copy, or delete it and rerun the command that wrote it"


def read_json(path, default=None, fix: str = UNREADABLE_FIX):
    """The JSON in ``path`` (``default`` if there is no such file). A file that is empty or not
    JSON (cut short by a crash or a full disk, edited by hand) raises :class:`UnreadableFile`,
    which names it and says what to do (``fix``)."""
    path = Path(path)
    if not path.exists():
        return default
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise UnreadableFile(path, "it is not text", fix) from None
    if not text.strip():
        raise UnreadableFile(path, "the file is empty", fix)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise UnreadableFile(path, f"not valid JSON, perhaps cut short ({exc.msg}, line {exc.lineno} "
                                   f"column {exc.colno})", fix) from None


def atomic_torch_save(obj, path) -> None:
    import torch

    atomic_write_via(path, lambda tmp: torch.save(obj, tmp))


def atomic_write_csv(path, rows: list[dict], fields: list[str] | None = None) -> None:
    if fields is None:
        fields = []
        for row in rows:
            fields.extend(k for k in row if k not in fields)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buffer.getvalue())


def read_csv(path) -> list[dict]:
    path = Path(path)
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))
