"""What a command writes: strict JSON, and output folders replaced atomically.

Strict JSON (RFC 8259): :func:`dumps` turns every non-finite float (NaN, ±inf) into
``null`` and numpy scalars/arrays into plain numbers/lists, then serializes with
``allow_nan=False`` — so no output of this package holds ``NaN`` or ``Infinity``.

Atomic output folders: :class:`OutputFolder` checks the target before anything is
simulated (one ``ValueError`` naming the problem), and gives a hidden staging folder
beside it (``.NAME.partial-XXXX``) to write into. :meth:`OutputFolder.commit` puts
the complete set in place in one step — on Linux by ``renameat2(RENAME_EXCHANGE)``,
which swaps the staging and the old folder atomically; elsewhere by two renames — so
a reader sees either the previous contents or the complete new set, never a mix.
Since the folder is replaced as a whole, a target that holds anything but this
package's outputs (``OUTPUT_NAMES``), or that holds the current folder, is refused up
front: nothing the user had is lost. A symbolic link to a folder is followed (the
folder it names is replaced, the link stays); the new folder gets the old one's
permissions (a new one, the usual ``0777 & ~umask``).
:meth:`OutputFolder.discard` (an interrupted or failed run) removes the staging
folder and leaves the target as it was.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

#: Every file name a command of this package writes into an output folder. On a
#: commit, an old folder's files of these names are replaced by the new set (or
#: dropped, when the new run does not produce them); other files are kept.
OUTPUT_NAMES = frozenset({
    "summary.json", "joints.png", "tip_error.png", "joint_velocities.png", "optimizer_guidance.png",
    "tip_path.png", "meshcat.html", "step_response.json", "step_response.png", "arms_demo.json",
    "arms_demo.png", "inputs.yaml",
})


def strict(value):
    """``value`` with non-finite floats as None and numpy types as plain Python (recursively)."""
    if isinstance(value, dict):
        return {str(k): strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    if isinstance(value, np.ndarray):
        return [strict(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        return x if math.isfinite(x) else None
    return value


def dumps(value, indent: int | None = 2) -> str:
    """Strict JSON text of ``value`` (see :func:`strict`)."""
    return json.dumps(strict(value), indent=indent, allow_nan=False)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swaps two paths (Linux ``renameat2``); False where the OS cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    errno = ctypes.get_errno()
    if errno in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: this filesystem cannot exchange
        return False
    raise OSError(errno, os.strerror(errno), str(b))


class OutputFolder:
    """A command's output folder, checked up front and replaced atomically at the end.

    Args:
      path: the target folder (created with its parents if missing).
      label: how messages name it (``"--out"`` on the command line).
    Raises:
      ValueError: ``path`` is empty, is a file, or cannot be created or written
        (the message names ``label``, the path and why).
    """

    def __init__(self, path, label: str = "out_dir"):
        text = os.fspath(path) if path is not None else ""
        if not str(text).strip():
            raise ValueError(f"{label} must name a folder; got an empty path")
        self.target = Path(text).expanduser().absolute()
        self.label = label
        if self.target.is_symlink() and self.target.is_dir():
            self.target = self.target.resolve()  # replace the folder it names; the link stays
        if self.target.exists() and not self.target.is_dir():
            raise ValueError(f"{label} {text!r} is a file, not a folder")
        cwd = Path.cwd().resolve()
        if self.target.exists() and (cwd == self.target.resolve() or self.target.resolve() in cwd.parents):
            raise ValueError(f"{label} {text!r} is (or holds) the current folder; a run replaces its output "
                             "folder as a whole: give it a folder of its own")
        if self.target.is_dir():
            try:
                foreign = sorted(e.name for e in self.target.iterdir()
                                 if e.name not in OUTPUT_NAMES and not e.name.startswith("."))
            except OSError as err:
                raise ValueError(f"{label} {text!r}: cannot read it ({err.strerror or err})") from err
            if foreign:
                shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
                raise ValueError(f"{label} {text!r} holds files this package did not write ({shown}); a run "
                                 "replaces its output folder as a whole: give an empty folder, a new one, or "
                                 "one with an earlier run's outputs")
        parent = self.target.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ValueError(f"{label} {text!r}: cannot create its parent folder {str(parent)!r} "
                             f"({err.strerror or err})") from err
        if not parent.is_dir():
            raise ValueError(f"{label} {text!r}: {str(parent)!r} is not a folder")
        try:
            self.staging = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.partial-", dir=parent))
            if self.target.is_dir():
                mode = self.target.stat().st_mode & 0o7777
            else:
                umask = os.umask(0)
                os.umask(umask)
                mode = 0o777 & ~umask
            os.chmod(self.staging, mode)
        except OSError as err:
            raise ValueError(f"{label} {text!r}: cannot write in {str(parent)!r} ({err.strerror or err})") from err
        self._done = False

    @property
    def path(self) -> Path:
        """Where to write the files (the staging folder until :meth:`commit`)."""
        return self.staging

    def commit(self) -> Path:
        """Moves the complete new set into place; returns the target."""
        if self._done:
            raise RuntimeError("this output folder was already committed or discarded")
        if self.target.is_dir():
            if _exchange(self.staging, self.target):
                shutil.rmtree(self.staging, ignore_errors=True)  # now the old contents
            else:
                old = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.old-", dir=self.target.parent))
                os.rmdir(old)
                os.rename(self.target, old)
                os.rename(self.staging, self.target)
                shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(self.staging, self.target)
        self._done = True
        return self.target

    def discard(self) -> None:
        """Removes the staging folder; the target keeps its previous contents."""
        if not self._done:
            shutil.rmtree(self.staging, ignore_errors=True)
            self._done = True

    def __enter__(self) -> "OutputFolder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        """On any exception the staging folder goes and the target keeps its previous contents; an
        interrupt (SIGINT/SIGTERM) is told which folder was kept (``out_dir``, for the CLI's message)."""
        if exc_type is not None:
            if isinstance(exc, KeyboardInterrupt):
                exc.out_dir = self.target
            self.discard()


__all__ = ["OUTPUT_NAMES", "OutputFolder", "dumps", "strict"]
