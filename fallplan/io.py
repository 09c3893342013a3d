"""Atomic file output: write to a temporary file beside the target, then rename it into place."""

from __future__ import annotations

import contextlib
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import yaml

from fallplan.errors import FallplanError


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None):
    """Yield a temporary path in the target's folder; on success rename it to ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was. The file gets
    the permissions of an ordinary new file (mkstemp's are owner-only).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix or path.suffix)
    os.close(fd)
    try:
        yield Path(temporary)
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_grid_csv(path: str | Path, values: np.ndarray) -> None:
    """Write a 2-D array as CSV: one row per first index, six decimals, no header."""
    with atomic_path(path) as temporary:
        np.savetxt(temporary, np.asarray(values), fmt="%.6f", delimiter=",")


#: What reading a broken file can raise, from numpy's npz reader, zipfile, PyYAML and the loaders'
#: own look-ups into the parsed content.
_READ_ERRORS = (
    OSError,
    EOFError,
    ValueError,
    KeyError,
    IndexError,
    TypeError,
    AttributeError,
    UnicodeDecodeError,
    zipfile.BadZipFile,
    yaml.YAMLError,
)


def _reason(error: BaseException) -> str:
    if isinstance(error, yaml.YAMLError):
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        return f"invalid YAML{where}: {getattr(error, 'problem', None) or error}"
    if isinstance(error, KeyError):
        return f"missing entry {error}"
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    text = str(error) or type(error).__name__
    return text if len(text) <= 200 else text[:200] + "..."


@contextlib.contextmanager
def reading(path: str | Path, what: str = "the file"):
    """Turn any error raised while reading or interpreting ``path`` into one :class:`FallplanError` naming it.

    Errors that are already a :class:`FallplanError` pass through unchanged.
    """
    try:
        yield
    except FallplanError:
        raise
    except _READ_ERRORS as error:
        raise FallplanError(f"{path}: cannot read {what} ({_reason(error)})") from None


def read_yaml(path: str | Path, what: str = "the file", expect: type | None = dict):
    """``yaml.safe_load`` of a file, with one-line errors naming it; ``expect`` checks the top-level type."""
    with reading(path, what):
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    if expect is not None and not isinstance(data, expect):
        raise FallplanError(f"{path}: cannot read {what} (expected a {expect.__name__}, got {type(data).__name__})")
    return data


def read_npz(path: str | Path, what: str = "the arrays") -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file (no pickle), with one-line errors naming it."""
    with reading(path, what), np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}
