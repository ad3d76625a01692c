"""Output folders of training runs: a run never writes into a folder that holds an earlier run's files unless
it is told to continue that run (``resume``) or to replace its outputs (``overwrite``)."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Iterable


def prepare_output_dir(path: str | Path, outputs: Iterable[str], *, resume: bool = False,
                       overwrite: bool = False) -> Path:
    """Create the folder ``path`` for a run whose files are ``outputs`` (names or glob patterns of the files
    and folders it writes there) and return it.

    An existing non-empty folder raises ``FileExistsError`` (naming it and a few of its entries) unless
    ``resume`` (the run continues the one there) or ``overwrite`` (``outputs`` are removed first; other files
    in the folder are left alone) is given."""
    if resume and overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"output folder {out} is a file")
    entries = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if entries and not (resume or overwrite):
        shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
        raise FileExistsError(f"output folder {out} is not empty ({shown}); pass --resume to continue the run "
                              "there or --overwrite to replace its outputs")
    if overwrite:
        for pattern in outputs:
            for p in sorted(out.glob(pattern)):
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out
