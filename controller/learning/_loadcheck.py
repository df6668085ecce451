"""Checks for :func:`controller.learning.store.load` on a file that may be hostile.

A hierarchy file is a zip of ``.npy`` members. ``np.load`` allocates what a member's
npy header declares before reading a byte of it, so a 2 kB file declaring 2**40
elements asks for 8 TiB. :func:`read_arrays` therefore parses each header first and
accepts a member only if its dtype is a plain number (or, for ``header``, a string;
never an object, so nothing is unpickled) and its declared size is exactly the bytes
the member holds; only then are those bytes read into the array. The other helpers check the JSON header's fields and the
arrays' dtypes and values, each failure a :class:`HierarchyFileError` naming the field.
"""

from __future__ import annotations

import math
import struct
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import IO, Any

import numpy as np

from controller.learning.errors import HierarchyFileError

#: members of one file; a save writes 4 + 8 per layer, plus the header
MAX_MEMBERS = 4096
#: a deflated member may expand at most this much (zip bombs); np.savez stores members
MAX_EXPANSION = 200
#: numeric dtype kinds an array may have: bool, signed, unsigned, floating
NUMERIC_KINDS = frozenset("biuf")
#: an npy header longer than this is refused (numpy's own default limit)
MAX_NPY_HEADER = 10_000

# What zipfile, zlib and numpy's npy parser raise on a damaged member.
_ZIP_ERRORS: tuple[type[BaseException], ...] = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    zlib.error,
    struct.error,
    OSError,
    EOFError,
    ValueError,
    KeyError,
    NotImplementedError,  # an unsupported compression method
    RuntimeError,  # an encrypted member
    OverflowError,
    SyntaxError,  # a header that is not a Python literal
    tokenize.TokenError,  # ... or not even Python tokens
    TypeError,
    MemoryError,
    RecursionError,
)


def _npy_header(fp: IO[bytes], name: str) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    version = np.lib.format.read_magic(fp)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(fp, max_header_size=MAX_NPY_HEADER)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(fp, max_header_size=MAX_NPY_HEADER)
    raise ValueError(f"npy format version {version} is not read here")


def read_arrays(p: Path) -> dict[str, np.ndarray]:
    """The arrays of the ``.npz`` file ``p`` by name, each checked before it is read.

    Raises:
        HierarchyFileError: not a zip, a member that is not a plain numeric (or
            ``header``: string) array, or one whose header declares more bytes than it has.
    """
    try:
        size = p.stat().st_size
        with zipfile.ZipFile(p) as zf:
            infos = zf.infolist()
            if len(infos) > MAX_MEMBERS:
                raise HierarchyFileError(f"{p}: {len(infos)} members, more than {MAX_MEMBERS}")
            arrays: dict[str, np.ndarray] = {}
            for info in infos:
                arrays[_member_name(p, info)] = _read_member(p, zf, info, size)
            return arrays
    except HierarchyFileError:
        raise
    except _ZIP_ERRORS as exc:
        text = (str(exc).strip() or type(exc).__name__).splitlines()[0][:200]
        raise HierarchyFileError(
            f"{p} is not a readable hierarchy file (truncated or foreign?): {text}"
        ) from None


def _member_name(p: Path, info: zipfile.ZipInfo) -> str:
    if not info.filename.endswith(".npy"):
        raise HierarchyFileError(f"{p}: member {info.filename!r} is not an .npy array")
    return info.filename[: -len(".npy")]


def _read_member(p: Path, zf: zipfile.ZipFile, info: zipfile.ZipInfo, size: int) -> np.ndarray:
    name = info.filename[: -len(".npy")]
    limit = size if info.compress_type == zipfile.ZIP_STORED else info.compress_size * MAX_EXPANSION
    if info.file_size > limit:
        raise HierarchyFileError(
            f"{p}: member {name} claims {info.file_size} bytes, more than the file can hold"
        )
    with zf.open(info) as fp:
        shape, fortran, dtype = _npy_header(fp, name)
        header_bytes = fp.tell()
        if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
            raise HierarchyFileError(f"{p}: {name} has dtype {dtype}, not a plain array")
        if dtype.kind not in (NUMERIC_KINDS | {"U"} if name == "header" else NUMERIC_KINDS):
            raise HierarchyFileError(f"{p}: {name} has dtype {dtype}, expected numbers")
        if any(not isinstance(n, int) or n < 0 for n in shape):
            raise HierarchyFileError(f"{p}: {name} has a bad shape {shape}")
        # Python ints: a product of huge dimensions cannot overflow here.
        declared = math.prod(shape) * dtype.itemsize
        if declared != info.file_size - header_bytes:
            raise HierarchyFileError(
                f"{p}: {name} declares shape {shape} of {dtype} ({declared} bytes) but holds "
                f"{info.file_size - header_bytes} bytes"
            )
        # Only now, the size known to be real: read it (what np.load would build, from
        # the bytes the member holds; bytearray keeps the array writable).
        data = bytearray(fp.read(declared))
    if len(data) != declared:
        raise HierarchyFileError(f"{p}: {name} is truncated")
    return np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")


def header_int(p: Path, d: dict[str, Any], key: str, lo: int, where: str = "") -> int:
    """``d[key]`` as an int >= ``lo`` (not a bool, not a float); else the field's name."""
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or v > 2**31:
        raise HierarchyFileError(
            f"{p}: header field '{where}{key}' must be an integer >= {lo}, got {v!r}"
        )
    return v


def check_real(p: Path, name: str, a: np.ndarray) -> None:
    """``a`` is an array of finite real numbers (not strings, not NaN or inf)."""
    if a.dtype.kind not in "biuf":
        raise HierarchyFileError(f"{p}: {name} has dtype {a.dtype}, expected numbers")
    if a.dtype.kind == "f" and a.size and not np.isfinite(a).all():
        bad = int(np.size(a) - np.count_nonzero(np.isfinite(a)))
        raise HierarchyFileError(f"{p}: {name} holds {bad} non-finite value(s) (NaN or inf)")


def check_integer(p: Path, name: str, a: np.ndarray) -> None:
    """``a`` is an array of integers (bool included: it converts exactly)."""
    if a.dtype.kind not in "biu":
        raise HierarchyFileError(f"{p}: {name} has dtype {a.dtype}, expected integers")
    if a.dtype.kind == "u" and a.size and int(a.max()) > np.iinfo(np.int64).max:
        raise HierarchyFileError(f"{p}: {name} holds a value beyond int64")


_TR_WEIGHTS = ("s_w", "a_w", "s2_w")
_TR_INDICES = ("s_idx", "a_idx", "s2_idx", "s2_at")


def check_transitions(
    p: Path, k: int, tr: dict[str, np.ndarray], n_states: int, n_actions: int
) -> None:
    """Layer ``k``'s stored transitions: N rows everywhere, indices integer and inside
    the layer's ``n_states`` / ``n_actions`` (``s2_at`` padded with -1), weights and
    durations finite numbers, each index paired with a weight of its shape."""
    dt = tr["dt"]
    if dt.ndim != 1:
        raise HierarchyFileError(f"{p}: L{k}_tr_dt has shape {dt.shape}, expected (N,)")
    n = dt.shape[0]
    check_real(p, f"L{k}_tr_dt", dt)
    for f in _TR_WEIGHTS:
        check_real(p, f"L{k}_tr_{f}", tr[f])
    for f in _TR_INDICES:
        check_integer(p, f"L{k}_tr_{f}", tr[f])
    for f in _TR_WEIGHTS + _TR_INDICES:
        a = tr[f]
        if a.ndim != 2 or a.shape[0] != n:
            raise HierarchyFileError(f"{p}: L{k}_tr_{f} has shape {a.shape}, expected ({n}, width)")
    for idx, w in (("s_idx", "s_w"), ("a_idx", "a_w"), ("s2_idx", "s2_w")):
        if tr[idx].shape != tr[w].shape:
            raise HierarchyFileError(
                f"{p}: L{k}_tr_{idx} {tr[idx].shape} and L{k}_tr_{w} {tr[w].shape} differ"
            )
    for f, lo, hi in (
        ("s_idx", 0, n_states),
        ("s2_idx", 0, n_states),
        ("a_idx", 0, n_actions),
        ("s2_at", -1, n_states),
    ):
        a = tr[f]
        if a.size and (int(a.min()) < lo or int(a.max()) >= hi):
            raise HierarchyFileError(
                f"{p}: L{k}_tr_{f} holds an index outside [{lo}, {hi}) of layer {k}"
            )
