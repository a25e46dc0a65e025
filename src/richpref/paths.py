"""Checks of output paths before anything is computed, so a bad one is one line of error.

A file's folder must exist (:func:`check_file_folder`: a mistyped path is refused rather
than silently created); an output folder may be made, as long as what it would be made in is
a writable folder (:func:`check_output_folder`). Nothing is created by either check.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from richpref.errors import OutputPathError

# OutputPathError: defined in richpref.errors (the one error root), re-exported here.


def check_file_folder(path: str | os.PathLike) -> Path:
    """Checks that the folder of the file ``path`` exists and is a writable folder.

    Returns:
        ``path`` as an absolute path.

    Raises:
        OutputPathError: saying which folder is missing, not a folder, or not writable.
    """
    path = Path(path).expanduser().absolute()
    if path.is_dir():
        raise OutputPathError(f"{path} is a folder; give a file name in it.")
    folder = path.parent
    if not folder.is_dir():
        if folder.exists():
            raise OutputPathError(f"{folder} is a file, not a folder.")
        raise OutputPathError(f"the folder {folder} does not exist; create it first.")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputPathError(f"the folder {folder} is not writable.")
    return path


def check_output_folder(path: str | os.PathLike) -> Path:
    """Checks that the folder ``path`` exists or can be made (it is not created here).

    ``path`` itself, if it exists, must be a folder, and its nearest existing ancestor a
    writable folder.

    Returns:
        ``path`` as an absolute path.

    Raises:
        OutputPathError: saying which path is a file or not writable.
    """
    path = Path(path).expanduser().absolute()
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        if existing == path:
            raise OutputPathError(f"{path} is a file, not a folder.")
        raise OutputPathError(f"cannot make the folder {path}: {existing} is a file.")
    if not os.access(existing, os.W_OK | os.X_OK):
        what = "the folder" if existing == path else f"cannot make the folder {path}: the folder"
        raise OutputPathError(f"{what} {existing} is not writable.")
    return path


@contextmanager
def atomic_directory(directory: str | os.PathLike) -> Iterator[Path]:
    """A temporary sibling of ``directory`` to write into, renamed to it when all went well.

    An interrupted or failed write leaves nothing behind: readers see the whole directory or
    none of it. The parent folder is created when missing.

    Yields:
        The temporary directory to fill.

    Raises:
        FileExistsError: when ``directory`` exists already.
    """
    directory = Path(directory)
    if directory.exists():
        raise FileExistsError(f"{directory} exists; remove it or choose another directory.")
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
    try:
        yield tmp
        tmp.rename(directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
