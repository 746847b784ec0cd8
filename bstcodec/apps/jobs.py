"""One file's job, shared by the single-file commands and each file of a batch.

:func:`encode_path` reads one recording and writes one ``.bst`` file;
:func:`decode_path` reads one ``.bst`` file and writes one recording. Both write
atomically (a staged file renamed into place) and raise :class:`~bstcodec.BstError`
subclasses for everything a user can get wrong.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import BstError, OutputError, UsageError


def default_output(path: str, suffix: str) -> str:
    from ..io import split_dataset_path

    if path == "-":
        return "-"
    return str(split_dataset_path(path)[0].with_suffix(suffix))


def _read_motion(path: str, rate: float | None = None):
    from ..io import read, safe_files, split_dataset_path

    if path != "-" and split_dataset_path(path)[1] is not None:
        file = split_dataset_path(path)[0]
        return read(path, rate=rate), (file.stat().st_size if file.exists() else None)
    suffix = Path(path).suffix.lower() if path != "-" else ".c3d"
    with safe_files.input_path(path, suffix) as p:
        return read(p, rate=rate), (p.stat().st_size if p.exists() else None)


#: Options of ``bstc encode`` passed to :func:`bstcodec.encode` as keyword arguments.
ENCODE_OPTIONS = (
    "rmse",
    "bytes",
    "model",
    "alpha",
    "search",
    "ks",
    "kt",
    "segment",
    "lossless",
    "max_error",
    "analogs",
    "analog_error",
    "find_copies",
)


def encode_options(args) -> dict:
    """The :func:`bstcodec.encode` keyword arguments of parsed ``bstc encode`` arguments."""
    return {name: getattr(args, name) for name in ENCODE_OPTIONS}


def encode_path(source: str, output: str, *, force: bool = False, rate: float | None = None, **options) -> bytes:
    """Encode one recording file into one ``.bst`` file, atomically.

    The single-file ``bstc encode`` and each file of a batch (:mod:`bstcodec.apps.batch`) run this.

    Parameters
    ----------
    source
        Input recording (any readable extension, ``file.h5:/dataset``), or ``-`` for standard input.
    output
        Output ``.bst`` path, or ``-`` for standard output.
    force
        Overwrite an existing output.
    rate
        Frame rate (Hz) for inputs that store none.
    **options
        Keyword arguments of :func:`bstcodec.encode` (``rmse``, ``bytes``, ``model``, ...).

    Returns
    -------
    bytes
        The ``.bst`` data written.
    """
    from ..codec import check_options, encode
    from ..io import RECORDING_EXTENSIONS, check_rate, safe_files, split_dataset_path

    check_options(**options)
    check_rate(rate)
    suffix = split_dataset_path(output)[0].suffix.lower() if output != "-" else ""
    if suffix in RECORDING_EXTENSIONS:  # (``bstc encode a.c3d b.c3d`` meaning two inputs: b.c3d is not an output)
        raise UsageError(f"{output}: a .bst output named as a recording ({suffix}); name it .bst, or give --out DIR")
    safe_files.check_output(output, force, source)
    motion, size = _read_motion(source, rate)
    data = encode(motion, source_bytes=size, **options)
    safe_files.write_output_bytes(output, data, force)
    return data


def parse_frames(text: str | None) -> slice | None:
    """The slice of a ``--frames START:STOP`` option (either end may be empty), or None."""
    if text is None:
        return None
    try:
        start, stop = text.split(":")
        return slice(int(start) if start else None, int(stop) if stop else None)
    except ValueError as exc:
        raise UsageError(f"--frames expects START:STOP, got {text!r}") from exc


def decode_path(source: str, output: str, *, force: bool = False, frames: slice | None = None) -> bytes:
    """Decode one ``.bst`` file into one recording file, atomically.

    The single-file ``bstc decode`` and each file of a batch (:mod:`bstcodec.apps.batch`) run this.

    Parameters
    ----------
    source
        Input ``.bst`` path, or ``-`` for standard input.
    output
        Output recording (the extension chooses the format; ``file.h5:/dataset`` adds a
        dataset to an HDF5 file), or ``-`` for standard output (C3D).
    force
        Overwrite an existing output.
    frames
        Decode only this frame range.

    Returns
    -------
    bytes
        The ``.bst`` data that was decoded.
    """
    from ..codec import decode
    from ..io import check_output_format, safe_files, split_dataset_path, write

    file, dataset = split_dataset_path(output) if output != "-" else (None, None)
    if dataset is None:
        safe_files.check_output(output, force, source)
    if output != "-":
        check_output_format(output)
    data = safe_files.read_input_bytes(source)
    if frames is None and output != "-" and Path(output).suffix.lower() == ".npy" and _is_long(data):
        from ..model.stream import decode_to_npy

        with safe_files.atomic_output(output, force, suffix=".npy") as tmp:
            decode_to_npy(data, tmp)  # block by block: bounded memory for long recordings
        return data
    motion = decode(data, frames=frames)
    if dataset is not None:  # a dataset inside an HDF5 file: written in place, staged by the writer
        if not file.parent.is_dir():
            raise OutputError(f"{file.parent}: no such directory")
        write(motion, output, overwrite=force)
        return data
    suffix = ".c3d" if output == "-" else Path(output).suffix
    with safe_files.atomic_output(output, force, suffix=suffix) as tmp:
        write(motion, tmp)
    return data


def _is_long(data: bytes) -> bool:
    """Whether a .bst holds more frames than the in-memory decoder is meant for."""
    from ..format.bitstream import read
    from ..model.stream import STREAM_FRAMES

    try:
        return read(data, frames=slice(0, 1)).coded.header.n_frames > STREAM_FRAMES
    except BstError:
        return False  # the regular decode reports the problem
