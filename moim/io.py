"""Shared ``.npz`` I/O: atomic writes and strict, schema-checked reads.

Every moim file carries ``format`` (e.g. ``"moim.human_motion"``) and an integer
``version``; readers reject other formats, unknown versions, missing keys, wrong shapes
and non-finite numbers, naming the file and the key.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from moim.errors import InputError


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists."""
    p = path.absolute()
    while not os.path.exists(p) and p != p.parent:  # os.path: a too-long name is no error
        p = p.parent
    return p


def _name_max(folder: Path) -> int:
    """Longest file name [bytes] the file system of ``folder`` takes."""
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return 255


def _check_writable_from(path: Path, target: Path) -> None:
    """``target`` (not yet existing) can be created below ``path``'s nearest existing ancestor."""
    base = _nearest_existing(target)
    if not base.is_dir():
        raise InputError(path, f"cannot write here: {base} is a file, not a folder")
    limit = _name_max(base)
    for part in path.absolute().relative_to(base).parts if path.absolute() != base else ():
        if len(os.fsencode(part)) > limit:
            raise InputError(
                path, f"cannot write here: the name {part[:40]}... is longer than {limit} bytes"
            )
    try:
        fd, probe = tempfile.mkstemp(prefix=".moim-write-check.", dir=base)
    except OSError as e:
        raise InputError(
            path, f"cannot write here: cannot create a file in {base} ({e.strerror or e})"
        ) from None
    os.close(fd)
    os.unlink(probe)


def check_output_file(path: str | Path) -> Path:
    """Fail before any work when ``path`` cannot be written as a file (a folder is in the way,
    a parent is a file, no write permission); creates nothing."""
    if str(path).endswith(("/", os.sep)):  # Path() would drop the slash and write the file
        raise InputError(path, "ends in a slash, which names a folder; expected a file name")
    path = Path(path)
    if os.path.isdir(path):
        raise InputError(path, "output is a folder, expected a file name")
    _check_writable_from(path, path.parent)
    if os.path.isfile(path):
        _check_replaceable(path)
    return path


_FS_IOC_GETFLAGS = 0x80086601  # Linux: a file's attributes (chattr/lsattr)
_FS_NO_REPLACE = {0x10: "immutable", 0x20: "append-only"}  # FS_IMMUTABLE_FL, FS_APPEND_FL


def _check_replaceable(path: Path) -> None:
    """An existing output whose attributes forbid replacing it (``chattr +i`` or ``+a``)
    fails now, not at the final rename after the work."""
    import array
    import fcntl

    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return  # unreadable: the write check or the rename reports it
    try:
        flags = array.array("i", [0])
        fcntl.ioctl(fd, _FS_IOC_GETFLAGS, flags, True)
    except OSError:
        return  # a file system without these attributes
    finally:
        os.close(fd)
    for bit, name in _FS_NO_REPLACE.items():
        if flags[0] & bit:
            raise InputError(
                path,
                f"the file exists and is {name} (lsattr shows it), so it cannot be replaced; "
                "pass another output or clear the attribute (chattr)",
            )


def check_not_input(
    output: str | Path,
    input_path: str | Path,
    problem: str = "output is the input file; pass another output (nothing was written)",
) -> None:
    """Refuse an output that names the input file (also through links or relative paths)."""
    if _same_file(output, input_path):
        raise InputError(output, problem)


def _same_file(a: str | Path, b: str | Path) -> bool:
    """``a`` and ``b`` name one file (also through links or relative paths); where one does
    not exist (or is a link loop), whether their resolved paths agree."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def check_distinct_inputs(paths: list[str | Path], flag: str) -> None:
    """Refuse a file listed twice (also through links or relative paths): a reference named
    twice would count double without a word."""
    seen: list[Path] = []
    for p in map(Path, paths):
        for q in seen:
            if _same_file(p, q):
                raise InputError(
                    p, f"listed twice in {flag}" + (f" (also as {q})" if q != p else "")
                )
        seen.append(p)


def check_output_dir(path: str | Path) -> Path:
    """Fail before any work when ``path`` cannot be used as an output folder (a file is in the
    way, a parent is a file, no write permission); creates nothing."""
    path = Path(path)
    if os.path.islink(path) and not os.path.exists(path):
        raise InputError(
            path,
            f"output folder is a link to {os.readlink(path)}, which does not exist or loops; "
            "remove the link or pass another folder",
        )
    if os.path.exists(path) and not path.is_dir():
        raise InputError(path, "output folder exists and is a file")
    _check_writable_from(path, path)
    return path


def atomic_write(path: str | Path, write_fn) -> Path:
    """Call ``write_fn(tmp_path)`` then rename into place: no half-written outputs."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # the temporary name stays within the file system's name limit for any output name
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.stem[:80]}.", suffix=path.suffix, dir=path.parent
        )
    except OSError as e:
        raise InputError(path, f"cannot write: {e.strerror or e}") from None
    os.close(fd)
    try:
        write_fn(Path(tmp))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_npz(path: str | Path, arrays: Mapping[str, Any]) -> Path:
    """Write ``arrays`` to ``path`` atomically (uncompressed ``.npz``, no pickles)."""

    def _write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})

    return atomic_write(path, _write)


def write_json(path: str | Path, obj: Any) -> Path:
    """Write JSON atomically."""

    def _write(tmp: Path) -> None:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")

    return atomic_write(path, _write)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Read every array of an ``.npz`` into memory; clear errors for missing/corrupt files."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file does not exist")
    if path.is_dir():
        raise InputError(path, "is a folder, expected an .npz file")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    with open(path, "rb") as f:
        magic = f.read(6)
    if magic == b"\x93NUMPY":
        raise InputError(path, "is a single .npy array (numpy.save), expected an .npz archive")
    if not magic.startswith(b"PK"):
        raise InputError(path, "not an .npz file (not a zip archive as numpy.savez writes)")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError:  # pickled object arrays
        raise InputError(
            path, "holds pickled (object) arrays, which moim does not load; expected plain arrays"
        ) from None
    except Exception as e:  # zipfile.BadZipFile, OSError, EOFError...
        raise InputError(path, f"not a readable .npz file ({type(e).__name__}: {e})") from None


def check_format(
    path: Path, data: Mapping[str, np.ndarray], fmt: str, versions: tuple[int, ...]
) -> int:
    """Check ``format`` and ``version`` keys; return the version."""
    if "format" not in data:
        raise InputError(path, f"missing key 'format' (expected a {fmt} file)")
    got = str(data["format"])
    if got != fmt:
        raise InputError(path, f"is a {got!r} file, expected {fmt!r}")
    if "version" not in data:
        raise InputError(path, "missing key 'version'")
    version = int(data["version"])
    if version not in versions:
        raise InputError(path, f"unknown {fmt} version {version}; this moim reads {list(versions)}")
    return version


def require(path: Path, data: Mapping[str, np.ndarray], key: str) -> np.ndarray:
    """Return ``data[key]`` or raise an error naming the file and the key."""
    if key not in data:
        raise InputError(path, f"missing key {key!r} (has: {', '.join(sorted(data))})")
    return data[key]


def check_array(
    path: Path,
    name: str,
    arr: np.ndarray,
    shape: tuple[int | None, ...],
    *,
    finite: bool = True,
    allow_nan: bool = False,
) -> np.ndarray:
    """Check dtype (numeric), shape (``None`` = any) and finiteness of one array."""
    arr = np.asarray(arr)
    if not np.issubdtype(arr.dtype, np.number) and arr.dtype != np.bool_:
        raise InputError(path, f"{name!r} must be numeric, got dtype {arr.dtype}")
    if arr.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, arr.shape, strict=False)
    ):
        want = "(" + ", ".join("T" if s is None else str(s) for s in shape) + ")"
        raise InputError(path, f"{name!r} has shape {arr.shape}, expected {want}")
    if finite and arr.dtype != np.bool_:
        bad = ~np.isfinite(arr) if not allow_nan else np.isinf(arr)
        if bad.any():
            rows = np.unique(np.nonzero(bad)[0])
            what = "infinite" if allow_nan else "NaN/infinite"
            raise InputError(
                path, f"{name!r} has {what} values in {rows.size} rows (first: {rows[:5].tolist()})"
            )
    return arr


def json_field(data: Mapping[str, np.ndarray], key: str, default: Any = None) -> Any:
    """Decode a JSON string stored as a 0-d array (settings, quality reports)."""
    if key not in data:
        return default
    return json.loads(str(data[key]))
