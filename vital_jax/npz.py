""".npz files read as what they declare before anything is decompressed (numpy and zipfile, no simulator).

An .npz is a zip of .npy members; each member's header states its shape and dtype. `npz_headers` reads only
those headers, and refuses a member that would inflate past its header's size, so a reader can check every
array against what it expects — and refuse a decompression bomb — before `np.load` decompresses anything.
Shared by the dataset pipeline (episodes, mask files) and the deploy bridge (parameter files).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
# Room for the .npy magic and header dict (a few hundred bytes in practice) beyond the array's bytes.
HEADER_ROOM = 4096


def npz_headers(path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """{array name: (shape, dtype)} of the .npz at `path`, from the .npy headers alone.

    Raises ValueError naming the member when one is not readable .npy (version, a member that is not .npy) or
    would decompress to more than its header declares (plus HEADER_ROOM); OSError/zipfile.BadZipFile from an
    unreadable file pass through (callers turn both into their own error naming the file)."""
    headers = {}
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            with archive.open(info) as member:
                try:
                    version = np.lib.format.read_magic(member)
                except ValueError:
                    raise ValueError(f"member {info.filename!r} is not an .npy array") from None
                if version not in HEADER_READERS:
                    raise ValueError(f"member {info.filename!r} is .npy version {version}; readable: "
                                     f"{sorted(HEADER_READERS)}")
                shape, _, dtype = HEADER_READERS[version](member)
            nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
            if info.file_size > nbytes + HEADER_ROOM:
                raise ValueError(f"member {info.filename!r} inflates to {info.file_size} bytes, its header "
                                 f"declares {nbytes}")
            headers[info.filename.removesuffix(".npy")] = (tuple(shape), dtype)
    return headers
