"""Checks of a C3D file's layout that ezc3d does not make, run before ezc3d reads the file.

ezc3d trusts the counts a file declares. On a damaged file it loops forever
(a parameter section cut short, a dimension count turned into billions of
loop iterations), reads garbage (zeros, ones, NaN for a cut parameter
section), allocates gigabytes or crashes the process (a negative description
length read as 4 GiB, an empty value where it takes the first), and it reads a
file cut in its data as a shorter recording, rewriting POINT:FRAMES to match.
This module reads the header and the parameter section itself, refuses what
would make ezc3d misbehave, and returns the frame count the file declares, so
that the reader can say when the file holds fewer.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

from ..errors import InputError
from ..extras import TYPE_CHAR, TYPE_FLOAT, TYPE_INT
from . import c3dheader

#: Parameter section bytes 2 and 3: its length in blocks, and its processor type.
SECTION_BLOCKS, SECTION_PROCESSOR = 2, 3
#: Processor type of DEC files (Intel's is 84; ezc3d refuses MIPS, 86, whose words are big-endian).
PROCESSOR_DEC = c3dheader.PROCESSOR_INTEL + 1
#: A DEC float is an IEEE float32 with its two 16-bit words swapped, four times too large.
DEC_FLOAT_FACTOR = 4
#: An integer POINT:FRAMES of -1 (0xFFFF unsigned): more than 65535 frames, counted elsewhere (ezc3d writes it).
LONG_FRAMES = 0xFFFF
#: Parameters ezc3d reads the first value of: present with no value, they crash it.
FIRST_VALUE_READ = frozenset(
    {
        ("POINT", "USED"),
        ("POINT", "SCALE"),
        ("POINT", "RATE"),
        ("POINT", "DATA_START"),
        ("POINT", "FRAMES"),
        ("ANALOG", "USED"),
        ("ANALOG", "GEN_SCALE"),
        ("ANALOG", "RATE"),
        ("FORCE_PLATFORM", "USED"),
    }
)


def declared_frames(p: Path) -> int | None:
    """POINT:FRAMES as ``p`` stores it (ezc3d reports the frames it could read instead).

    Returns
    -------
    The count, or None when it cannot be told (no C3D header, a MIPS file, no
    readable POINT:FRAMES, or -1 for "more than 65535"): ezc3d then decides.

    Raises
    ------
    InputError
        When the parameter section is cut short or declares what ezc3d cannot read safely.
    """
    section = _parameter_section(p)
    if section is None or section[SECTION_PROCESSOR] not in (c3dheader.PROCESSOR_INTEL, PROCESSOR_DEC):
        return None
    records = _records(section, p)
    for (group, name), (kind, values) in records.items():
        if (group, name) in FIRST_VALUE_READ and kind != TYPE_CHAR and not values:
            raise InputError(f"{p}: C3D parameter {group}:{name} has no value")
    kind, value = records.get(("POINT", "FRAMES"), (None, b""))
    try:
        if kind == TYPE_INT:
            frames = struct.unpack_from("<H", value)[0]
            return None if frames == LONG_FRAMES else frames
        if kind == TYPE_FLOAT and section[SECTION_PROCESSOR] == PROCESSOR_DEC:
            return int(struct.unpack("<f", value[2:4] + value[:2])[0] / DEC_FLOAT_FACTOR)
        if kind == TYPE_FLOAT:
            return int(struct.unpack_from("<f", value)[0])
    except (struct.error, ValueError, OverflowError):
        return None
    return None


def _parameter_section(p: Path) -> bytes | None:
    """The parameter section as the file stores it; None when the file has no C3D header (ezc3d then says why).

    Raises
    ------
    InputError
        When the file ends inside the section.
    """
    with open(p, "rb") as f:
        header = f.read(c3dheader.BLOCK_BYTES)
        if len(header) < c3dheader.BLOCK_BYTES or header[1] != c3dheader.SIGNATURE or header[0] < 1:
            return None
        f.seek((header[0] - 1) * c3dheader.BLOCK_BYTES)
        section = f.read(c3dheader.SECTION_HEADER_BYTES)
        if len(section) == c3dheader.SECTION_HEADER_BYTES:
            size = max(section[SECTION_BLOCKS] * c3dheader.BLOCK_BYTES, c3dheader.SECTION_HEADER_BYTES)
            section += f.read(size - len(section))
    if len(section) < c3dheader.SECTION_HEADER_BYTES or len(section) < section[SECTION_BLOCKS] * c3dheader.BLOCK_BYTES:
        raise InputError(f"{p}: truncated C3D file: it ends inside its parameter section")
    return section


def _records(section: bytes, p: Path) -> dict[tuple[str, str], tuple[int, bytes]]:
    """(group, parameter) -> (type, value bytes) of the section's parameters, walked as ezc3d walks them.

    A record is: name length (a signed byte, negative when locked), group id
    (negative for a group, the owning group's for a parameter), the name, the
    offset of the next record counted from this field; then a parameter's type
    (bytes per value, -1 for characters), dimension count, dimensions and
    values; then a description length and the description. The walk stops
    where ezc3d's does (a zero name length or offset) or at the section's end
    (where ezc3d reads on into the file).

    Raises
    ------
    InputError
        When a parameter's values run past the section, or its non-zero
        dimensions multiply to more than the section's length (ezc3d reads as
        many values as the dimensions multiply to, and loops over them even
        when a zero one leaves no value: a damaged dimension count makes either
        billions), or a description length is negative (ezc3d reads it as 4 GiB),
        or a text parameter has no dimension (ezc3d takes the first and crashes).
    """
    groups: dict[int, str] = {}
    found: dict[tuple[int, str], tuple[int, bytes]] = {}
    at = c3dheader.SECTION_HEADER_BYTES
    try:
        while at < len(section):
            length, group = struct.unpack_from("<bb", section, at)
            if length == 0:
                break
            name = section[at + 2 : at + 2 + abs(length)].decode("latin-1").upper()
            link = at + 2 + abs(length)
            described = link + c3dheader.WORD_BYTES
            if group < 0:
                groups[-group] = name
            else:
                kind, n_dims = struct.unpack_from("<bB", section, described)
                if kind == TYPE_CHAR and not n_dims:
                    raise InputError(f"{p}: C3D parameter {name!r} is text with no dimension (not even its length)")
                first = described + 2 + n_dims
                dims = section[first - n_dims : first]
                size = abs(kind) * math.prod(dims)
                if first + size > len(section) or math.prod(d for d in dims if d) > len(section):
                    raise InputError(f"{p}: C3D parameter {name!r}: its {n_dims} dimensions overrun the section")
                found[(group, name)] = (kind, section[first : first + size])
                described = first + size
            if struct.unpack_from("<b", section, described)[0] < 0:
                raise InputError(f"{p}: C3D parameter or group {name!r} has a negative description length")
            step = struct.unpack_from("<H", section, link)[0]
            if step == 0:
                break
            at = link + step
    except struct.error:  # a record running off the section: ezc3d reads on into the file
        pass
    return {(groups.get(group, ""), name): value for (group, name), value in found.items()}
