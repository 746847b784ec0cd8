"""The ``bstc`` command line.

Exit status: 0 success, 1 usage error, 2 bad input data (unreadable or corrupt
file), 3 budget cannot be met, 4 output cannot be written, 70 internal error,
130 interrupted. Errors are one line on stderr; ``--debug`` adds the traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path

from ..errors import EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK, BstError, UsageError
from . import PROG
from .allocator import keep_freed_memory
from .jobs import decode_path, default_output, encode_options, encode_path, parse_frames


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are :class:`UsageError` (exit 1, one line).

    A command's options may come between its file names, as with xz or zstd (``bstc decode
    a.bst --frames 0:100 a.c3d``): the commands' parsers parse intermixed arguments, which
    plain argparse refuses once a list of names (``nargs="*"``) has been matched.
    """

    intermixed = False

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{message} (see '{self.prog} --help')")

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        if not self.intermixed or (args is not None and "--" in args):  # ('--': names after it, the plain parse)
            return super().parse_known_args(args, namespace)
        self.intermixed = False  # (the intermixed parse calls this method again, for the plain parse)
        try:
            return self.parse_known_intermixed_args(args, namespace)
        finally:
            self.intermixed = True


class _CommandParser(_Parser):
    """The parser of one command (``encode``, ``decode``...): options anywhere among its arguments."""

    intermixed = True


def _common() -> argparse.ArgumentParser:
    common = _Parser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show a traceback on errors")
    common.add_argument("-q", "--quiet", action="store_true", help="no warnings, no summary")
    common.add_argument("-v", "--verbose", action="store_true", help="print a summary of each result")
    return common


def build_parser() -> argparse.ArgumentParser:
    common = _common()
    parser = _Parser(
        prog=PROG,
        description="Compress motion-capture recordings with the bilinear spatiotemporal basis model.",
        epilog="exit status: 0 ok, 1 usage, 2 bad input data, 3 budget cannot be met, 4 cannot write output",
        parents=[common],
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"bstcodec {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_CommandParser)

    enc = sub.add_parser("encode", parents=[common], help="compress a recording into .bst")
    enc.add_argument("input", help="input recording (.c3d, .trc, .npz, ...), or - for standard input")
    enc.add_argument("output", nargs="*", help="output .bst (default: input with .bst), or -; with --out, more inputs")
    budget = enc.add_mutually_exclusive_group()
    budget.add_argument("--rmse", help="3D RMSE budget: 2mm, 0.2cm, 0.002m (bare number: mm; default 1mm)")
    budget.add_argument("--bytes", help="file size budget: 20000, 20k, 1.5M")
    enc.add_argument("--lossless", action="store_true", help="reconstruct exactly the values the source stored")
    enc.add_argument("--max-error", help="no valid sample farther than this from the original (e.g. 5mm)")
    enc.add_argument("--model", choices=("auto", "paper"), help="auto (default) or the paper's rectangular model")
    enc.add_argument("--alpha", type=float, help="paper model: share of shape vectors (default 0.2, the 20-80 rule)")
    enc.add_argument("--search", action="store_true", help="paper model: optimal alpha search instead of 20-80")
    enc.add_argument("--ks", type=int, help="paper model: number of PCA shape vectors")
    enc.add_argument("--kt", type=int, help="paper model: number of DCT trajectory vectors")
    enc.add_argument("--segment", type=int, help="auto model: DCT segment length in frames")
    enc.add_argument(
        "--no-copies",
        action="store_false",
        dest="find_copies",
        help="do not store repeated stretches of trajectories as copies (COPY)",
    )
    enc.add_argument("--rate", type=float, help="frame rate (Hz) for inputs that store none (.npy)")
    enc.add_argument(
        "--analogs",
        choices=("lossless", "lossy", "drop"),
        default="lossless",
        help="analog channels: lossless (default), lossy (with --analog-error) or drop",
    )
    enc.add_argument("--analog-error", type=float, help="largest error per analog sample, in the channel's units")
    enc.add_argument(
        "--drop-analogs",
        action="store_const",
        const="drop",
        dest="analogs",
        help="do not store analog channels (same as --analogs drop)",
    )
    enc.add_argument("-f", "--force", action="store_true", help="overwrite the output")
    _batch_options(enc, ".bst")
    enc.set_defaults(func=cmd_encode)

    dec = sub.add_parser("decode", parents=[common], help="decompress a .bst file")
    dec.add_argument("input", help="input .bst, or - for standard input")
    dec.add_argument(
        "output", nargs="*", help="output recording (.c3d, .trc, .npy, .npz, .h5, .csv), or -; with --out, more inputs"
    )
    dec.add_argument("--frames", help="decode only frames START:STOP (0-based, stop excluded)")
    dec.add_argument("-f", "--force", action="store_true", help="overwrite the output")
    _batch_options(dec, ".c3d")
    dec.set_defaults(func=cmd_decode)

    info = sub.add_parser("info", parents=[common], help="describe .bst files")
    info.add_argument("inputs", nargs="+", help=".bst files, or -")
    info.add_argument(
        "--json", action="store_true", help="machine-readable output (for several files, a list with their names)"
    )
    info.set_defaults(func=cmd_info)

    ver = sub.add_parser("verify", parents=[common], help="check the CRC and decode (exit 0 only if sound)")
    ver.add_argument("inputs", nargs="+", help=".bst files")
    ver.set_defaults(func=cmd_verify)

    demo = sub.add_parser("demo", parents=[common], help="encode and decode the bundled sample recording")
    demo.add_argument("-o", "--out", default="bstc-demo", help="directory for the demo files (default: bstc-demo)")
    demo.add_argument("--rmse", default="2mm", help="RMSE budget (default 2mm)")
    demo.add_argument("-f", "--force", action="store_true", help="overwrite files in the directory")
    demo.set_defaults(func=cmd_demo)

    # --- study (issue 4): options owned by bstcodec/apps/study.py ---
    study = sub.add_parser("study", parents=[common], help="reproduce the paper's experiments on recordings")
    study.add_argument("inputs", nargs="+", help="recordings (.c3d)")
    study.add_argument("--out", required=True, help="report directory")
    study.add_argument("-f", "--force", action="store_true", help="overwrite files in the report directory")
    study.add_argument(
        "--no-codec",
        action="store_true",
        help="skip measuring real .bst sizes of PCA-DCT at the optimal alpha (faster)",
    )
    study.set_defaults(func=_lazy("study"))
    # --- end study ---

    # --- view (issue 8): options owned by bstcodec/apps/view.py ---
    view = sub.add_parser("view", parents=[common], help="write a self-contained HTML player of a recording")
    view.add_argument("input", help=".bst (or .c3d) recording")
    view.add_argument("--compare", help="original recording to overlay, coloured by error")
    view.add_argument("-o", "--output", help="output .html (default: input with .html)")
    view.add_argument(
        "--up", choices=("auto", "x", "y", "z"), default="auto", help="vertical axis (default: guessed from the data)"
    )
    view.add_argument("-f", "--force", action="store_true", help="overwrite the output")
    view.set_defaults(func=_lazy("view"))
    # --- end view ---

    # --- plot (issue 8): options owned by bstcodec/plot.py ---
    plot = sub.add_parser("plot", parents=[common], help="write PNG figures of the error of a decoded recording")
    plot.add_argument("input", help=".bst recording")
    plot.add_argument("--compare", required=True, help="original recording")
    plot.add_argument("-o", "--out", required=True, help="output directory")
    plot.add_argument(
        "--budgets",
        default="0.5,1,2,4",
        help="RMSE budgets of the rate-distortion curve, comma-separated (default 0.5,1,2,4 mm; 'none' to skip it)",
    )
    plot.add_argument("--worst", type=int, default=3, help="number of worst markers whose trajectories are drawn")
    plot.add_argument("-f", "--force", action="store_true", help="overwrite files in the directory")
    plot.set_defaults(func=_lazy("plot"))
    # --- end plot ---
    return parser


def _batch_options(parser: argparse.ArgumentParser, suffix: str) -> None:
    """Batch mode (bstcodec/apps/batch.py): inputs are files, directories or globs."""
    group = parser.add_argument_group("batch mode (when --out is given)")
    group.add_argument("--out", help="output directory: encode/decode every input file into it")
    group.add_argument("--jobs", type=int, default=1, help="parallel worker processes (default 1)")
    group.add_argument("--to", default=suffix, help=f"output extension in batch mode (default {suffix})")
    group.add_argument(
        "--recursive", action="store_true", help="look into sub-directories of directory inputs (mirrored in --out)"
    )


def _lazy(module: str):
    """Command implemented by ``bstcodec.apps.<module>.run(args) -> int``, imported on use."""

    def run(args) -> int:
        import importlib

        return importlib.import_module(f"bstcodec.apps.{module}").run(args)

    return run


# --------------------------------------------------------------------------- commands


def _single_output(args, suffix: str) -> str:
    """The output of a one-file command; batch mode goes to bstcodec.apps.batch."""
    if len(args.output) > 1:
        raise UsageError("several inputs need --out DIR (batch mode)")
    if args.input != "-" and Path(args.input).is_dir():
        raise UsageError(f"{args.input}: is a directory (for each of its files, give --out DIR)")
    return args.output[0] if args.output else default_output(args.input, suffix)


def cmd_encode(args) -> int:
    if args.out is not None:
        from .batch import run_encode

        return run_encode(args)
    output = _single_output(args, ".bst")
    data = encode_path(args.input, output, force=args.force, rate=args.rate, **encode_options(args))
    if args.verbose and not args.quiet:
        _print_summary(data, output)
    return EXIT_OK


def cmd_decode(args) -> int:
    if args.out is not None:
        from .batch import run_decode

        return run_decode(args)
    output = _single_output(args, ".c3d")
    decode_path(args.input, output, force=args.force, frames=parse_frames(args.frames))
    return EXIT_OK


def cmd_info(args) -> int:
    from ..coding.entropy import interpreted

    with interpreted():  # a file's head: a few symbols, decoded without numba (half a second less)
        return _describe(args)


def _describe(args) -> int:
    from ..io import safe_files
    from .info import render, summary

    if len(args.inputs) == 1:  # one file: its description, or its error as any command's
        info = summary(safe_files.read_input_bytes(args.inputs[0]))
        print(json.dumps(info, indent=2, sort_keys=True) if args.json else render(info, args.inputs[0]))
        return EXIT_OK
    described = []

    def describe(path: str, data: bytes) -> None:
        info = summary(data)
        if args.json:
            described.append({"file": path, **info})
        else:
            print(render(info, path) + "\n")

    status = _for_each_file(args.inputs, describe)
    if args.json:
        print(json.dumps(described, indent=2, sort_keys=True))
    return status


def cmd_verify(args) -> int:
    from ..codec import decode

    def check(path: str, data: bytes) -> None:
        motion = decode(data)
        if not args.quiet:
            print(f"{path}: OK ({len(data)} bytes, {motion.n_frames} frames x {motion.n_markers} markers)")

    return _for_each_file(args.inputs, check)


def _for_each_file(paths: list[str], fn: Callable[[str, bytes], None]) -> int:
    """``fn(path, data)`` for each file in turn, going past one that fails: it is reported on
    stderr (as ``xz -l`` and ``zstd -t`` do). Returns the worst failure's exit status (0: none)."""
    from ..io import safe_files

    status = EXIT_OK
    for path in paths:
        try:
            fn(path, safe_files.read_input_bytes(path))
        except BstError as exc:
            print(f"{path}: FAILED: {exc}", file=sys.stderr)
            status = max(status, exc.exit_code)
    return status


def cmd_demo(args) -> int:
    from ..codec import decode, encode, error_of
    from ..io import read, safe_files, write
    from ..io.samples import DEMO_SAMPLE
    from ..motion import worst_sample
    from .info import worst_line

    out = safe_files.make_directory(args.out)
    bst, c3d = out / (DEMO_SAMPLE.stem + ".bst"), out / (DEMO_SAMPLE.stem + ".decoded.c3d")
    for p in (bst, c3d):
        safe_files.check_output(str(p), args.force)
    motion = read(DEMO_SAMPLE)
    data = encode(motion, rmse=args.rmse, source_bytes=DEMO_SAMPLE.stat().st_size)
    safe_files.write_output_bytes(str(bst), data, args.force)
    decoded = decode(data)
    with safe_files.atomic_output(str(c3d), args.force, suffix=".c3d") as tmp:
        write(decoded, tmp)
    rmse, worst = error_of(motion, decoded)
    source = DEMO_SAMPLE.stat().st_size
    print(f"sample    {DEMO_SAMPLE.name}: {motion.n_frames} frames x {motion.n_markers} markers, {source} bytes")
    print(f"encoded   {bst}: {len(data)} bytes ({source / len(data):.1f}x smaller than the C3D)")
    print(f"decoded   {c3d}: 3D RMSE {rmse:.3f} mm (budget {args.rmse}), max error {worst:.2f} mm")
    where = worst_sample(motion.points, decoded.points)
    if where is not None and where.error > 0:
        print(f"worst     {worst_line(motion.labels[where.marker], where.marker, where.frame, where.spike)}")
    return EXIT_OK


def _print_summary(data: bytes, name: str) -> None:
    from .info import render, summary

    print(render(summary(data), name), file=sys.stderr)


# --------------------------------------------------------------------------- entry point


def main(argv: list[str] | None = None) -> int:
    """Run ``bstc``; return the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv
    quiet = "-q" in argv or "--quiet" in argv
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return 1
        keep_freed_memory()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            status = args.func(args)
        if not quiet:
            for w in _unique(caught):
                print(f"{PROG}: warning: {w.message}", file=sys.stderr)
        return status
    except BstError as exc:
        if debug:
            traceback.print_exc()
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:  # noqa: BLE001 - last line of defence: one line, no traceback
        if debug:
            traceback.print_exc()
        print(f"{PROG}: internal error: {type(exc).__name__}: {exc} (run with --debug for details)", file=sys.stderr)
        return EXIT_INTERNAL


def _unique(caught) -> list:
    seen, out = set(), []
    for w in caught:
        key = str(w.message)
        if key not in seen:
            seen.add(key)
            out.append(w)
    return out


if __name__ == "__main__":
    raise SystemExit(main())
