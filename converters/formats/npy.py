"""NumPy ``.npy`` arrays (TartanAir depth and segmentation), read without pickles or trust.

The header (magic, version, then a Python literal with ``descr``, ``fortran_order`` and ``shape``)
is parsed by numpy's own header reader, with its size limit, before anything else: object
arrays (which would need unpickling) are refused, the frame size is checked against the pixel
limit, and the payload must be exactly ``prod(shape) * itemsize`` bytes, so a truncated or
padded file is a FormatError naming it, as is anything the header parser raises. Every such
error is one line: numpy's own texts run over three lines (its header-size limit suggests
``allow_pickle=True``) or quote the whole header, so the size limit is checked here first and
numpy's other texts are cut to one bounded line.
"""

from __future__ import annotations

import io
import math
import re
import struct
from pathlib import Path

import numpy as np

from converters.formats._files import check_pixel_count, describe_exception, read_file
from converters.formats.errors import FormatError, PathLike

NPY_MAGIC = b"\x93NUMPY"
HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
MAX_HEADER_BYTES = 10000  # numpy's own default limit for the header literal
# the header length field after the magic and version: 2 bytes in version 1.0, 4 after
HEADER_LENGTH_FORMATS = {(1, 0): "<H", (2, 0): "<I"}
MAX_PROBLEM_CHARS = 160  # of a header error quoted from numpy (some quote the whole header)


def read_npy(path: PathLike) -> np.ndarray:
    """The array in an ``.npy`` file, C-contiguous in native byte order.

    Raises FormatError for a file that is not an ``.npy`` of a supported version, holds Python
    objects, has a frame (its first two dimensions) over the pixel limit, or whose payload is
    shorter or longer than its header says.
    """
    data = read_file(path)
    if not data.startswith(NPY_MAGIC):
        raise FormatError(path, "not a NumPy .npy file (bad magic)")
    stream = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(stream)
        if version not in HEADER_READERS:
            raise FormatError(path, f"unsupported .npy format version {version[0]}.{version[1]}")
        _check_header_length(path, data, version)
        shape, fortran_order, dtype = HEADER_READERS[version](stream, max_header_size=MAX_HEADER_BYTES)
    except FormatError:
        raise
    except Exception as err:  # noqa: BLE001 - whatever the header parser raises, the file is at fault
        raise FormatError(path, f"corrupt .npy header: {_one_line(describe_exception(err))}") from err
    if any(size < 0 for size in shape):
        raise FormatError(path, f"corrupt .npy header: negative size in shape {shape}")
    if dtype.hasobject:
        raise FormatError(path, f".npy holds Python objects (dtype {dtype}); refused, never unpickled")
    if len(shape) >= 2:
        check_pixel_count(path, shape[1], shape[0], ".npy")
    count = math.prod(shape)
    offset = stream.tell()
    expected, actual = count * dtype.itemsize, len(data) - offset
    if actual != expected:
        side = "short" if actual < expected else "long"
        raise FormatError(path, f".npy payload too {side}: {actual} bytes after the header, expected {expected} "
                                f"({' x '.join(map(str, shape)) or 'scalar'} {dtype})")
    values = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    array = values.reshape(shape, order="F" if fortran_order else "C")
    return np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("="))


def _check_header_length(path: PathLike, data: bytes, version: tuple[int, int]) -> None:
    """Refuse a header longer than numpy reads from an untrusted file, in one line."""
    length_format = HEADER_LENGTH_FORMATS[version]
    start = len(NPY_MAGIC) + 2
    if len(data) < start + struct.calcsize(length_format):
        raise FormatError(path, "corrupt .npy header: the file ends inside it")
    (length,) = struct.unpack_from(length_format, data, start)
    if length > MAX_HEADER_BYTES:
        raise FormatError(path, f"corrupt .npy header: {length} bytes long, over the "
                                f"{MAX_HEADER_BYTES}-byte limit (a real one is about 128)")


def _one_line(text: str) -> str:
    """``text`` on one line of at most MAX_PROBLEM_CHARS characters, without the memory
    addresses of object reprs (``<ast.Call object at 0x7f...>``), which differ run to run."""
    text = " ".join(re.sub(r" at 0x[0-9a-fA-F]+", "", text).split())
    return text if len(text) <= MAX_PROBLEM_CHARS else text[:MAX_PROBLEM_CHARS - 3] + "..."


def write_npy(path: PathLike, array: np.ndarray) -> None:
    """Write ``array`` (no objects) as an ``.npy`` file; missing folders are created."""
    array = np.asarray(array)
    if array.dtype.hasobject:
        raise FormatError(path, "cannot write an object array as .npy")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as stream:
        np.save(stream, array, allow_pickle=False)
