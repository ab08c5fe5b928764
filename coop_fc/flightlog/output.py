"""The output folder a verb writes into.

Shared by the `log` verbs (export, plot, replay) and by the verbs that write a run's results
(`sim`, `reproduce`, `demo`): an output folder that is a file, or lies below one, is refused
before anything is written, naming it, as the companion refuses a flight log that exists.
"""

from __future__ import annotations

import errno
from pathlib import Path


def output_folder(path: Path) -> Path:
    """Make the folder `path` (parents too) that a verb writes into and return it, once
    `check_output_folder` has found no file in its way."""
    check_output_folder(path)
    path.mkdir(parents=True, exist_ok=True)
    return path


def check_output_folder(path: Path) -> None:
    """Refuse a file where the folder `path` or a folder above it would be, as an OSError naming
    `path`, which the command line says in one line (`cannot write PATH: it is a file, not a
    folder (…)`); make nothing (a verb that checks its folders before a run that may be refused
    for its configuration)."""
    for existing in (path, *path.parents):
        if existing.exists():
            if not existing.is_dir():
                which = "it is" if existing == path else f"{existing} is"
                raise FileExistsError(
                    errno.EEXIST,
                    f"{which} a file, not a folder (give --out a folder, or move the file away)",
                    str(path),
                )
            return
