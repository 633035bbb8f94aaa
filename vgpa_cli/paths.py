"""The faults a path named by the user can have, said in one line before any work is done.

Three faults, for a folder to write into, a file to write, a file or folder to read:
- a file where a folder is needed (the path itself, or one of its parents: then no folder can
  be made there);
- a folder where a file is needed;
- no permission (`os.access`, for the user running vgpa; root passes every such test).

`*_fault(path)` says why a path cannot be used (None: it can), for callers that word the
error themselves (the database engine); `check_*(path, what)` raises a `PathError` naming
`what` (the option, e.g. `--out`) and the path. A command checks its paths first, so a
command that would run for minutes fails at once; what it then writes is created as before.
"""

from __future__ import annotations

import os
from pathlib import Path

from vgpa_cli.errors import VgpaError


class PathError(VgpaError):
    """A path the user named cannot be used as asked: the message names it and says why."""


def _existing_ancestor(path: Path) -> Path:
    """The nearest part of `path` (itself or a parent) that exists."""
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def dir_fault(path: str | Path, subject: str = "it") -> str | None:
    """Why files cannot be written into the folder `path` (made if absent), or None;
    `subject` is how the message names `path` itself."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            return f"{subject} is a file, not a folder"
        if not os.access(path, os.W_OK | os.X_OK):
            return f"no permission to write in {subject}"
        return None
    top = _existing_ancestor(path)
    where = _relative(top)
    if not top.is_dir():
        return f"{where} is a file, so no folder can be made there"
    if not os.access(top, os.W_OK | os.X_OK):
        return f"no permission to make a folder in {where}"
    return None


def file_fault(path: str | Path) -> str | None:
    """Why the file `path` cannot be written (its folder made if absent), or None."""
    path = Path(path)
    if path.is_dir():
        return "it is a folder, not a file"
    if path.exists():
        return None if os.access(path, os.W_OK) else "no permission to write it"
    return dir_fault(path.parent, subject=_relative(path.parent.absolute()))


def read_fault(path: str | Path, folder: bool = False) -> str | None:
    """Why `path` cannot be read as a file (or, with `folder`, as a folder), or None."""
    path = Path(path)
    if not path.exists():
        return "no such folder" if folder else "no such file"
    if folder and not path.is_dir():
        return "it is a file, not a folder"
    if not folder and path.is_dir():
        return "it is a folder, not a file"
    mode = os.R_OK | os.X_OK if folder else os.R_OK
    return None if os.access(path, mode) else "no permission to read it"


def _raise(fault: str | None, path: Path, what: str) -> Path:
    if fault is not None:
        raise PathError(f"{what} {path}: {fault}")
    return path


def check_out_dir(path: str | Path, what: str = "--out") -> Path:
    """`path` as a folder to write into, or a `PathError`."""
    return _raise(dir_fault(path), Path(path), what)


def check_out_file(path: str | Path, what: str = "--out") -> Path:
    """`path` as a file to write, or a `PathError`."""
    return _raise(file_fault(path), Path(path), what)


def check_in_file(path: str | Path, what: str) -> Path:
    """`path` as a file to read, or a `PathError`."""
    return _raise(read_fault(path), Path(path), what)


def check_in_dir(path: str | Path, what: str) -> Path:
    """`path` as a folder to read, or a `PathError`."""
    return _raise(read_fault(path, folder=True), Path(path), what)


def _relative(p: Path) -> str:
    """`p` relative to the working folder when it is inside it (as the user wrote it)."""
    try:
        return str(p.relative_to(Path.cwd())) or "."
    except ValueError:
        return str(p)


def os_error_line(e: OSError) -> str:
    """One line for an OSError of a path fault that got past the checks."""
    what = f": {e.filename}" if e.filename else ""
    return f"{e.strerror or type(e).__name__}{what}"


PATH_FAULTS = (PermissionError, FileExistsError, NotADirectoryError, IsADirectoryError)
"""The OSErrors of the three faults: the CLI shows any of them as one line, exit code 2."""
