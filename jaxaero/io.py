"""Files written and read by jaxaero: atomic writes and one error type for damaged files.

Every result file, figure, checkpoint and cache entry jaxaero writes goes through :func:`atomic_write`:
the bytes go to a temporary file with a name unique to the process (``mkstemp`` in the same directory),
are flushed to disk, and the file is then moved onto its final name with ``os.replace``, which is
atomic on POSIX. A reader therefore sees either the previous file or the complete new one, never a
truncated one, and an interrupted writer leaves no temporary file behind (it is removed on any
exception, ``KeyboardInterrupt`` included). Two processes writing the same name never share a
temporary file.

A file that exists but cannot be used (truncated, empty, corrupt, written by something else) raises
:class:`DamagedFileError`, which names the file and says what to do; the ``jaxaero`` command prints it
as one line.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import tempfile
from collections.abc import Callable, Iterator
from typing import IO, Any

__all__ = [
    "cache_dir",
    "DamagedFileError",
    "DirectoryInUseError",
    "atomic_write",
    "write_bytes",
    "write_text",
    "write_json",
    "save_npz",
    "save_figure",
    "read_json",
    "load_npz",
    "remove_stale_temporaries",
]

_TMP_SUFFIX = ".tmp"


def cache_dir(*parts: str) -> pathlib.Path:
    """jaxaero's cache directory (generated code, reproduced results), joined with ``parts``.

    ``$JAXAERO_CACHE_DIR`` if set, else ``~/.cache/jaxaero``: the one environment variable the library
    reads. The directory is not created here; writers create what they need.
    """
    root = os.environ.get("JAXAERO_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "jaxaero")
    return pathlib.Path(root, *parts)


class DamagedFileError(ValueError):
    """A file jaxaero wrote (or expected to have written) is truncated, corrupt or foreign.

    ``path`` is the file; ``advice`` says what to do (delete it, resume elsewhere, ...). It is a
    ``ValueError`` so existing ``except ValueError`` handlers keep treating it as bad input.
    """

    def __init__(self, path: os.PathLike | str, problem: str, advice: str = "") -> None:
        self.path = pathlib.Path(path)
        self.problem = problem
        self.advice = advice
        msg = f"{self.path}: {problem}"
        if advice:
            msg += f"; {advice}"
        super().__init__(msg)


class DirectoryInUseError(RuntimeError):
    """Another process holds the lock of a directory (:func:`directory_lock`); the ``jaxaero`` command
    prints it as one line with exit status 1."""


def atomic_write(path: os.PathLike | str, write: Callable[[IO[bytes]], Any], mode: int = 0o644) -> pathlib.Path:
    """Call ``write(f)`` on a binary file that becomes ``path`` only once ``write`` has returned.

    The temporary file lives beside ``path`` (same filesystem, so ``os.replace`` is atomic) under a
    name unique to this call. On any exception it is removed and the exception propagates; ``path``
    keeps its previous content. Returns ``path``.
    """
    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name + ".", suffix=_TMP_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)  # mkstemp creates 0600; results are ordinary files
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def write_bytes(path: os.PathLike | str, data: bytes) -> pathlib.Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda f: f.write(data))


def write_text(path: os.PathLike | str, text: str) -> pathlib.Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: os.PathLike | str, obj: Any, indent: int = 2) -> pathlib.Path:
    """Write ``obj`` as JSON to ``path`` atomically (``allow_nan`` off would reject NaN results; they are
    written as JSON's ``NaN`` extension, which :func:`read_json` reads back)."""
    return write_text(path, json.dumps(obj, indent=indent) + "\n")


def save_npz(path: os.PathLike | str, compressed: bool = False, **arrays: Any) -> pathlib.Path:
    """``numpy.savez`` (or ``savez_compressed``) onto ``path`` atomically."""
    import numpy as np  # noqa: PLC0415

    fn = np.savez_compressed if compressed else np.savez
    return atomic_write(path, lambda f: fn(f, **arrays))


def save_figure(fig: Any, path: os.PathLike | str, **kwargs: Any) -> pathlib.Path:
    """``fig.savefig`` onto ``path`` atomically; the format comes from ``path``'s suffix."""
    path = pathlib.Path(path)
    fmt = kwargs.pop("format", path.suffix.lstrip(".") or "png")
    return atomic_write(path, lambda f: fig.savefig(f, format=fmt, **kwargs))


def read_json(path: os.PathLike | str, what: str = "JSON file", advice: str = "") -> Any:
    """The JSON value in ``path``; :class:`DamagedFileError` if it is empty, truncated or not JSON.

    A missing file raises ``FileNotFoundError`` as usual (the caller knows whether that is an error).
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DamagedFileError(path, f"{what} is not UTF-8 text", advice) from None
    except IsADirectoryError:
        raise DamagedFileError(path, f"{what} is a directory", advice) from None
    if not text.strip():
        raise DamagedFileError(path, f"{what} is empty", advice)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise DamagedFileError(
            path, f"{what} is truncated or not valid JSON ({exc.msg} at line {exc.lineno})", advice
        ) from None


def load_npz(path: os.PathLike | str, what: str = "array file", advice: str = "") -> dict[str, Any]:
    """Every array of the ``.npz`` file ``path``, read in full (so a bad CRC shows here, not later);
    :class:`DamagedFileError` naming the file if it is empty, truncated or corrupt."""
    import zipfile  # noqa: PLC0415

    import numpy as np  # noqa: PLC0415

    path = pathlib.Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except (
        zipfile.BadZipFile,
        EOFError,
        OSError,
        ValueError,
        KeyError,
        NotImplementedError,
        MemoryError,
        SyntaxError,
        TypeError,
    ) as exc:  # what zipfile/numpy raise on damaged bytes (a flipped byte in a
        # header gives an unknown compression method, a huge shape or an unparsable dict)
        raise DamagedFileError(path, f"{what} is truncated or corrupt ({type(exc).__name__}: {exc})", advice) from None


def remove_stale_temporaries(directory: os.PathLike | str) -> list[pathlib.Path]:
    """Remove the temporary files that :func:`atomic_write` calls killed by a signal it cannot catch
    (``SIGKILL``, power loss) left in ``directory``; returns what was removed. Only call it while no
    other process writes into ``directory`` (a run directory's lock holder does)."""
    removed: list[pathlib.Path] = []
    directory = pathlib.Path(directory)
    if not directory.is_dir():
        return removed
    for p in directory.iterdir():
        if p.name.startswith(".") and p.name.endswith(_TMP_SUFFIX) and p.is_file():
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
                removed.append(p)
    return removed


@contextlib.contextmanager
def directory_lock(directory: os.PathLike | str, name: str = ".lock") -> Iterator[pathlib.Path]:
    """Hold an exclusive ``flock`` on ``directory/name`` for the ``with`` block, so a second process
    that wants to write into the same directory fails at once (``BlockingIOError`` -> ``RuntimeError``
    naming the directory) instead of interleaving its files with ours. The lock dies with the process,
    so a killed run never leaves the directory locked."""
    import fcntl  # noqa: PLC0415

    directory = pathlib.Path(directory)
    lock_path = directory / name
    fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DirectoryInUseError(
                f"{directory} is in use by another jaxaero process (it holds {lock_path}); "
                "wait for it to finish or choose another directory"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        yield lock_path
    finally:
        os.close(fd)


def replace_directory(new: os.PathLike | str, old: os.PathLike | str) -> None:
    """Put the directory ``new`` in the place of the directory ``old`` in one step, then delete what ``old`` held.

    On Linux the two are swapped by ``renameat2(RENAME_EXCHANGE)``, so at every instant ``old``'s path
    names either the complete old or the complete new directory; where that call is missing the old
    directory is first renamed aside (a crash between the two renames leaves it beside ``old`` under a
    hidden ``.tmp`` name). ``new`` must be on the same filesystem (e.g. a ``mkdtemp`` sibling). A lock
    held on a file inside ``new`` (:func:`directory_lock`) stays held: it moves with the directory.
    """
    import shutil  # noqa: PLC0415

    new, old = os.fspath(new), os.fspath(old)
    if _rename_exchange(new, old):
        shutil.rmtree(new)  # the name ``new`` now holds the old content
        return
    aside = tempfile.mkdtemp(
        dir=os.path.dirname(os.path.abspath(old)), prefix="." + os.path.basename(old) + ".", suffix=".old" + _TMP_SUFFIX
    )
    os.rmdir(aside)
    os.rename(old, aside)
    os.rename(new, old)
    shutil.rmtree(aside)


def _rename_exchange(a: str, b: str) -> bool:
    """Swap the paths ``a`` and ``b`` atomically (Linux ``renameat2``); False where unsupported."""
    import ctypes  # noqa: PLC0415
    import errno  # noqa: PLC0415
    import sys  # noqa: PLC0415

    if not sys.platform.startswith("linux"):
        return False
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):  # this filesystem or kernel cannot swap
        return False
    raise OSError(err, os.strerror(err), b)


__all__ += ["directory_lock", "replace_directory"]
