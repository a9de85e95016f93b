"""File I/O with one-line errors: atomic writes (a failure never leaves a half-written output
file) and reads that name the file.

Every file the project writes whole goes through `atomic_output` (or `write_atomic` on top of
it), so each gets the mode any other tool would give it: 0666 less the user's umask."""

from __future__ import annotations

import os
import tempfile
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from mission.errors import PlanFileError, ScenarioError

#: Where Linux reports the umask without changing it (kernel 4.7 and later).
_PROC_STATUS = "/proc/self/status"


def current_umask() -> int:
    """The process's umask.

    os.umask can only be read by setting it, and it is process-wide: a thread creating a file
    between the set and the restore would get the wrong mode. So /proc is asked first, and the
    set-and-restore is only the fallback where there is no /proc (macOS, old kernels)."""
    try:
        with open(_PROC_STATUS, encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_output(path: str | os.PathLike[str], *, binary: bool = True) -> Iterator[IO[Any]]:
    """A file object to write `path` through: a temporary file in the same folder, renamed over
    `path` when the block ends without an exception and deleted when it raises.

    The rename is atomic on POSIX, so readers see either the old file or the whole new one.
    Text mode is UTF-8 with newlines written as given. For writers that want a file object
    rather than bytes (matplotlib's savefig, csv), so they need not render to memory first."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8", "newline": ""})) as fh:
            # mkstemp makes the file 0600 and the rename keeps that: give it the mode open() would.
            os.fchmod(fh.fileno(), 0o666 & ~current_umask())
            yield fh
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write `data` (bytes, or text as UTF-8) to `path` atomically (`atomic_output`)."""
    with atomic_output(path, binary=isinstance(data, bytes)) as fh:
        fh.write(data)
    return Path(path)


def check_output_dir(path: str | os.PathLike[str], *, option: str) -> None:
    """PlanFileError (naming `option`) unless `path` is a folder we can write in or could create.
    Creates nothing: commands call it before long work, so that work is not lost to a typo, and
    a refused command must leave no output behind."""
    target = Path(path)
    probe = target
    while not probe.exists() and probe.parent != probe:  # the nearest part that exists decides
        probe = probe.parent
    if not probe.is_dir():
        raise PlanFileError(f"{option} {target}: {probe} is a file, not a folder; give a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise PlanFileError(f"{option} {target}: cannot write in {probe} (permission denied); give a folder you can write to")


def read_text(path: str | os.PathLike[str], what: str) -> str:
    """A UTF-8 text file's contents; a missing or unreadable one is one PlanFileError naming the
    file: "no such {what}", "cannot read {what}: ..."."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PlanFileError(f"{p}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanFileError(f"{p}: cannot read {what}: {exc}") from None


def read_toml(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """A TOML file's tables; a missing, unreadable or malformed file is one ScenarioError naming
    the file (`what` says which kind of file was expected)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{p}: no such {what} file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: cannot read: {exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None
