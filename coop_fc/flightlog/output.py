"""The output folder a verb writes into, and the files an earlier run of it left there.

Shared by the `log` verbs (export, plot, replay), by the verbs that write a run's results
(`sim`, `reproduce`, `demo`) and by the companion for its flight log's folder: an output folder
that is a file, or lies below one, is refused before anything is written, naming it, as the
companion refuses a flight log that exists. The `log` verbs that fill a folder with files of
their own names (`log plot`, `log export`) find those of an earlier run with `earlier_files`,
so that the command line refuses the folder, or with `--overwrite` replaces them and removes
those it does not write again.
"""

from __future__ import annotations

import errno
from collections.abc import Iterable
from pathlib import Path


def output_folder(path: Path, *, give: str = "--out a folder") -> Path:
    """Make the folder `path` (parents too) that a verb writes into and return it, once
    `check_output_folder` has found no file in its way."""
    check_output_folder(path, give=give)
    path.mkdir(parents=True, exist_ok=True)
    return path


def check_output_folder(path: Path, *, give: str = "--out a folder") -> None:
    """Refuse a file where the folder `path` or a folder above it would be, as an OSError naming
    `path`, which the command line says in one line (`cannot write PATH: it is a file, not a
    folder (give --out a folder, or move the file away)`, `give` naming what the user gives the
    folder with); make nothing (a verb that checks its folders before a run that may be refused
    for its configuration)."""
    for existing in (path, *path.parents):
        if existing.exists():
            if not existing.is_dir():
                which = "it is" if existing == path else f"{existing} is"
                raise FileExistsError(
                    errno.EEXIST,
                    f"{which} a file, not a folder (give {give}, or move the file away)",
                    str(path),
                )
            return


def earlier_files(out_dir: str | Path, names: Iterable[str]) -> list[Path]:
    """The files in `out_dir` named as one of `names` (a verb's own files: an earlier run's), in
    the order of `names`, each once."""
    out = Path(out_dir)
    return [path for name in dict.fromkeys(names) if (path := out / name).is_file()]
