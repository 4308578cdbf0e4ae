"""Where commands write: output paths checked before any work, run folders written atomically.

Rules (every command that writes follows them):

- an output folder that exists and is not empty is refused unless ``force`` (``--force``), which
  replaces it (a run's folder only once the run has finished);
- an output file may be overwritten, but must not be a folder;
- a path whose parent cannot be created or written is refused before anything runs;
- a folder derived from a scenario's name stays inside ``runs/`` (names are checked by the
  schema: ``swarmpc.scenario.schema.NAME_PATTERN``).

A refused path is a :class:`UsageError`: the command line prints it as one line and exits 2.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable

#: Default parent of run and campaign folders.
RUNS = Path("runs")


class UsageError(Exception):
    """Bad input from the user: exit code 2, message only."""


class WriteError(Exception):
    """Writing the outputs failed (disk full, removed folder): exit code 1, message only."""


def _writable_ancestor(path: Path, option: str) -> None:
    """The nearest existing ancestor of ``path`` must be a folder we may create entries in."""
    parent = path.parent
    while not parent.exists():
        if parent == parent.parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: cannot write in {parent} (permission denied)")


def check_output_dir(path: str | Path, force: bool = False, option: str = "--out") -> Path:
    """``path`` checked as an output folder (nothing is written); returns it as a Path.

    Refused: an existing file, an existing non-empty folder without ``force``, a folder whose
    parent cannot be created or written."""
    out = Path(path)
    if str(path).strip() == "":
        raise UsageError(f"{option}: empty path; expected a folder path")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {out}: exists and is not a folder; expected a folder path")
    if out.is_dir():
        if any(out.iterdir()) and not force:
            raise UsageError(f"{option} {out}: folder exists and is not empty; "
                             f"choose another folder or add --force to replace it")
        if not os.access(out, os.W_OK | os.X_OK):
            raise UsageError(f"{option} {out}: cannot write in this folder (permission denied)")
        if force and not os.access(out.parent if out.parent != out else out, os.W_OK | os.X_OK):
            raise UsageError(f"{option} {out}: cannot replace it (permission denied on {out.parent})")
    else:
        _writable_ancestor(out, option)
    return out


def prepare_output_dir(path: str | Path, force: bool = False, option: str = "--out") -> Path:
    """For commands that write into their folder as they go (a campaign): check ``path`` as
    :func:`check_output_dir` does, then, with ``force``, empty an existing folder. Returns it."""
    out = check_output_dir(path, force, option)
    if force and out.is_dir():
        for item in out.iterdir():
            if item.is_dir() and not item.is_symlink():
                shutil.rmtree(item)
            else:
                item.unlink()
    return out


def check_output_file(path: str | Path, option: str = "--out", suffix: str | None = None) -> Path:
    """``path`` checked as an output file (nothing is written): not a folder, its parent
    creatable and writable, and ending in ``suffix`` if given. Returns it as a Path."""
    out = Path(path)
    if str(path).strip() == "" or out.is_dir():
        raise UsageError(f"{option} {out}: is a folder; expected a file path")
    if suffix is not None and out.suffix.lower() != suffix:
        raise UsageError(f"{option} {out}: expected a file name ending in {suffix}")
    if out.exists() and not os.access(out, os.W_OK):
        raise UsageError(f"{option} {out}: cannot overwrite this file (permission denied)")
    _writable_ancestor(out, option)
    return out


def default_dir(name: str) -> Path:
    """``runs/NAME-YYYYmmdd-HHMMSS`` (a new folder; the name is a checked scenario name)."""
    out = RUNS / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    stem, n = out, 1
    while out.exists():  # two runs within a second
        n += 1
        out = stem.with_name(f"{stem.name}-{n}")
    return out


def write_dir_atomically(out: Path, write: Callable[[Path], None]) -> None:
    """Write a folder so that a failure leaves ``out`` as it was: ``write`` fills a hidden
    folder inside ``out`` (nothing is written outside the chosen folder); once it has
    succeeded, the old contents of ``out`` (if any: the caller checked it with
    :func:`check_output_dir`, so they are there only with ``--force``) are replaced by it."""
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".partial-", dir=out))
    try:
        try:
            write(tmp)
        except OSError as exc:
            raise WriteError(f"writing {out}: {exc.strerror or exc}; nothing was kept") from None
        for item in list(out.iterdir()):
            if item == tmp:
                continue
            if item.is_dir() and not item.is_symlink():
                shutil.rmtree(item)
            else:
                item.unlink()
        for item in list(tmp.iterdir()):
            item.replace(out / item.name)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    shutil.rmtree(tmp, ignore_errors=True)
