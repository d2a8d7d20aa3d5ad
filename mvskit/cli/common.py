"""Helpers shared by the sub-commands: the error path, argument groups, output checks."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import yaml

from mvskit.cli.errors import CLIError, ExitCode, Terminated, report
from mvskit.io.output import OutputFolder, check_writable, prepare_output_file


def run_command(args: argparse.Namespace) -> int:
    """Runs ``args.handler`` and turns every failure into one message and an exit code
    (:mod:`mvskit.cli.errors`)."""
    handler: Callable[[argparse.Namespace], int | None] = args.handler
    try:
        with signals():
            return int(handler(args) or 0)
    except BrokenPipeError:
        # the reader went away (``mvskit components --json | head``): stop quietly, and keep
        # the interpreter from reporting the same error again when it flushes stdout at exit
        with contextlib.suppress(OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return int(ExitCode.BROKEN_PIPE)
    except Terminated:
        print(f"mvskit {args.command}: terminated", file=sys.stderr)
        return int(ExitCode.TERMINATED)
    except Exception as exc:
        return report(args.command, exc)
    except KeyboardInterrupt as exc:
        return report(args.command, exc)


@contextlib.contextmanager
def signals() -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` in the main thread while the block runs, so that
    cleanup runs as for Ctrl-C (a killed ``mvskit`` removes its temporary files)."""

    def terminate(signum: int, frame: object) -> None:
        raise Terminated()

    try:
        previous = signal.signal(signal.SIGTERM, terminate)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def output_folder(flag: str) -> Callable[[str], str]:
    """An argparse ``type`` for an output folder: refuses, before any work, a path that
    cannot be written (:func:`~mvskit.io.output.check_writable`, exit 5)."""

    def check(text: str) -> str:
        check_writable(text, folder=True, flag=flag)
        return text

    return check


def output_file(flag: str) -> Callable[[str], str]:
    """An argparse ``type`` for an output file (see :func:`output_folder`)."""

    def check(text: str) -> str:
        check_writable(text, folder=False, flag=flag)
        return text

    return check


def output_path(flag: str) -> Callable[[str], str]:
    """An argparse ``type`` for an output that is a file or a folder (an existing folder,
    or a path ending in ``/``, is a folder)."""

    def check(text: str) -> str:
        folder = os.path.isdir(text) or text.endswith(("/", os.sep))
        check_writable(text, folder=folder, flag=flag)
        return text

    return check


def warn_empty(name: str, report: Any) -> None:
    """Prints why a fusion kept no points (``report.empty``), when it kept none."""
    if getattr(report, "empty", None):
        print(f"warning: {name}: {report.empty}", file=sys.stderr)


def add_switch(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, flag: str, help: str
) -> None:
    """An on/off flag, off unless given."""
    parser.add_argument(flag, action="store_true", help=help)


def add_overwrite(parser: argparse.ArgumentParser, what: str = "earlier results") -> None:
    add_switch(parser, "--overwrite", f"replace {what} (mvskit deletes only what it wrote)")


#: The compute types a network runs in: the keys of :data:`mvskit.network.PRECISIONS`,
#: named here so that ``--help`` does not import torch (a test checks that they agree).
PRECISIONS = ("fp32", "bf16", "fp16")


def add_forward_timing(
    parser: argparse.ArgumentParser, *, threads: Sequence[int], precision_help: str
) -> None:
    """``--size HxW``, ``--views``, ``--threads``, ``--repeats`` and ``--precision fp32
    [bf16 ...]``: what a forward benchmark measures (``mvskit bench`` and the side-by-side
    benchmarks of ``benchmarks/``), each thread count and precision a row of its table."""
    parser.add_argument(
        "--size",
        default=(512, 640),
        type=size_type(),
        metavar="HxW",
        help="input size HxW (default 512x640)",
    )
    parser.add_argument("--views", type=int, default=5)
    parser.add_argument(
        "--threads",
        type=int,
        nargs="+",
        default=list(threads),
        help="torch thread counts to measure (each in its own process)",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--precision", nargs="+", choices=PRECISIONS, default=["fp32"], help=precision_help
    )


def add_inference_flags(parser: argparse.ArgumentParser) -> None:
    """How a command that runs a network over a dataset runs it: ``--num-workers``,
    ``--device``, ``--precision`` (the network's compute type, docs/inference.md),
    ``--no-previews`` and ``--no-progress``."""
    parser.add_argument("--num-workers", type=int, default=1, help="data-loading processes")
    parser.add_argument("--device", help="cpu, cuda or cuda:N (default: cuda when available)")
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        default="fp32",
        help="compute type of the extractor, aggregators and regularizers; hypotheses, "
        "geometry and the depth head stay float32 (default fp32)",
    )
    add_switch(parser, "--no-previews", "skip the PNG previews")
    add_switch(parser, "--no-progress", "no progress bars")


def require_folder(path: str, flag: str) -> Path:
    """``path`` as a folder that exists, else a data error naming ``flag``."""
    folder = Path(path)
    if not folder.is_dir():
        what = "is a file, not a folder" if folder.exists() else "no such folder"
        raise CLIError(f"{flag} {path}: {what}", ExitCode.DATA)
    return folder


def add_command(
    sub: Any,
    name: str,
    handler: Callable[[argparse.Namespace], int | None],
    help: str,
    description: str | None = None,
) -> argparse.ArgumentParser:
    parser = sub.add_parser(name, help=help, description=description or help)
    parser.set_defaults(handler=handler)
    return parser


Handler = Callable[[argparse.Namespace], "int | None"]
Register = Callable[[Any], argparse.ArgumentParser]


def command(
    name: str,
    handler: Handler,
    help: str,
    description: str | None = None,
    *,
    arguments: Callable[[argparse.ArgumentParser], None] | None = None,
) -> Register:
    """The ``register(subparsers)`` of a command module: adds ``mvskit NAME`` (or an action
    of a :func:`group`), run by ``handler``, with the options ``arguments`` adds."""

    def register(sub: Any) -> argparse.ArgumentParser:
        parser = add_command(sub, name, handler, help, description)
        if arguments is not None:
            arguments(parser)
        return parser

    return register


def group(
    name: str,
    help: str,
    *actions: Register,
    description: str | None = None,
    metavar: str = "ACTION",
) -> Register:
    """The ``register(subparsers)`` of a command with actions (``mvskit data check``): each
    of ``actions`` is a :func:`command` registered below ``mvskit NAME``."""

    def register(sub: Any) -> argparse.ArgumentParser:
        parser = sub.add_parser(name, help=help, description=description or help)
        inner = parser.add_subparsers(dest=f"{name}_action", metavar=metavar)
        inner.required = True
        for action in actions:
            action(inner)
        return parser

    return register


def add_overrides(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value (dotted key, YAML value); repeatable",
    )


def print_table(rows: Sequence[Sequence[Any]], header: Sequence[str]) -> None:
    cells = [[str(c) for c in header]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for n, row in enumerate(cells):
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
        if n == 0:
            print("  ".join("-" * w for w in widths))


def add_scan_import_arguments(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--low``, ``--high``, ``--margin``, ``--num-depth``, ``--max-sources``: how a scan
    imported from a sparse reconstruction (``colmap2mvs``, ``sfm``) gets its depth ranges
    and pairs (:func:`scan_import_options`)."""
    for flag, kind, default, text in (
        ("--low", float, 1.0, "percentile of point depths for depth_min"),
        ("--high", float, 99.0, "percentile of point depths for depth_max"),
        ("--margin", float, 0.1, "widen the range by this fraction on each side"),
        ("--num-depth", int, 192, "NUM_DEPTH written to the cam files"),
        ("--max-sources", int, 10, "source views listed per view in pair.txt"),
    ):
        p.add_argument(flag, type=kind, default=default, help=f"{text} (default {default:g})")


def scan_import_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of :func:`add_scan_import_arguments`' options."""
    return {
        "percentiles": (args.low, args.high),
        "margin": args.margin,
        "num_depth": args.num_depth,
        "max_sources": args.max_sources,
    }


def print_views(views: Sequence[Any]) -> None:
    """The table of the views of an imported scan (``colmap2mvs``, ``sfm``): id, image,
    depth range, points and first sources; and a warning for views without sources."""
    print_table(
        [
            (
                v.view,
                v.name,
                f"{v.depth_min:.4g}",
                f"{v.depth_max:.4g}",
                v.num_points,
                " ".join(str(s) for s in v.sources[:4]) + (" ..." if len(v.sources) > 4 else ""),
            )
            for v in views
        ],
        ("view", "image", "depth_min", "depth_max", "points", "sources"),
    )
    lonely = [v.view for v in views if not v.sources]
    if lonely:
        print(f"warning: views {lonely} share no point with another view and have no sources")


def print_json(data: Any) -> None:
    print(json.dumps(data, indent=2, sort_keys=False))


def add_dataset_arguments(p: argparse.ArgumentParser) -> None:
    """``--data`` and the dataset selection (:func:`add_dataset_selection`) shared by the
    commands that read a dataset folder."""
    p.add_argument("--data", required=True, metavar="DIR", help="dataset folder")
    add_dataset_selection(p)


def add_dataset_selection(p: argparse.ArgumentParser) -> None:
    """``--kind``, ``--num-views``, ``--scans``, ``--resize``, ``--option``: which samples
    of a dataset folder, and how they are read."""
    p.add_argument(
        "--kind",
        default="auto",
        help="layout: auto (default: detect), mvsnet, dtu_train, dtu_test, blendedmvs, tanks",
    )
    p.add_argument(
        "--num-views",
        type=int,
        help="views per sample, reference included (0: every listed source)",
    )
    p.add_argument("--scans", help="comma-separated scan names, one scan name, or a list file")
    p.add_argument("--resize", help="resolution policy, e.g. official:864x1152 (docs/data.md)")
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any other dataset option (YAML value), e.g. interval_scale=1.06; repeatable",
    )


def add_checkpoint_run_arguments(
    p: argparse.ArgumentParser, *, checkpoint_optional: bool = False
) -> None:
    """``CHECKPOINT``, the dataset selection (:func:`add_dataset_arguments`) and ``--out``:
    what every command that runs a checkpoint over a dataset folder reads.
    ``checkpoint_optional``: the command can run something else instead (``infer
    --backend onnxruntime --model``)."""
    p.add_argument(
        "checkpoint",
        metavar="CHECKPOINT",
        nargs="?" if checkpoint_optional else None,
        help="mvskit checkpoint",
    )
    add_dataset_arguments(p)
    p.add_argument(
        "--out", required=True, metavar="OUT", type=output_folder("--out"), help="output folder"
    )
    add_overwrite(p, "the results of an earlier run in OUT")
    add_switch(p, "--resume", "keep the scans an earlier run into OUT finished and do the rest")


def dataset_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``build_dataset`` options of :func:`add_dataset_arguments`' arguments."""
    options: dict[str, Any] = {}
    for item in args.option:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise CLIError(f"--option {item!r}: expected KEY=VALUE")
        try:
            options[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise CLIError(f"--option {item!r}: value is not valid YAML: {exc}") from None
    if args.num_views is not None:
        if args.num_views == 1 or args.num_views < 0:
            raise CLIError(
                f"--num-views {args.num_views}: expected 2 or more (the reference and at "
                f"least one source), or 0 for every listed source"
            )
        options["num_views"] = args.num_views or None
    if args.scans:
        options["scans"] = args.scans.split(",") if "," in args.scans else args.scans
    if args.resize:
        options["resize"] = args.resize
    return options


def scan_pairs(dataset: Any) -> dict[str, list]:
    """Each scan's pair-file entries, for the output's ``pair.txt``."""
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.io import read_pair

    pairs = {}
    for scan in getattr(dataset, "scans", []):
        try:
            pairs[scan] = read_pair(dataset.pair_file(scan))
        except (AttributeError, NotImplementedError, OSError, ValueError):
            continue
    return pairs


def size_type(minimum: int = 1) -> Callable[[str], tuple[int, int]]:
    """An argparse ``type`` parsing ``HxW`` into ``(H, W)``, each at least ``minimum``."""

    def parse(text: str) -> tuple[int, int]:
        try:
            h, w = (int(v) for v in text.lower().split("x"))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected HxW such as 512x640, got {text!r}"
            ) from None
        if h < minimum or w < minimum:
            raise argparse.ArgumentTypeError(
                f"the size must be at least {minimum}x{minimum}, got {text!r}"
            )
        return h, w

    return parse


def prepare_run_output(args: argparse.Namespace, dataset: Any, command: str) -> Any:
    """Checks ``--out`` before ``mvskit COMMAND`` writes a scan folder per scan of
    ``dataset`` into it, and returns the dataset to run.

    Earlier results of mvskit in OUT are refused unless ``--overwrite`` (which removes
    them, and nothing else) or ``--resume`` (which keeps the scans an earlier run finished
    and drops them from the returned dataset); a scan folder that mvskit did not write is
    refused always. The marker that lists what mvskit writes is written before any work.
    """
    if args.overwrite and args.resume:
        raise CLIError("give either --overwrite or --resume, not both")
    folder = OutputFolder(args.out, command)
    scans = [str(s) for s in getattr(dataset, "scans", [])]
    produces = [*scans, *RUN_OUTPUTS.get(command, ())]
    finished = folder.prepare(
        produces, overwrite=args.overwrite, resume=args.resume, resumable=True
    )
    done = [s for s in scans if s in finished]
    if done:
        print(f"--resume: keeping {len(done)} finished scan(s) of {args.out}: {', '.join(done)}")
        dataset = dataset.without_scans(done)
    folder.record(produces)
    return dataset


#: What a command writes into OUT besides one folder per scan.
RUN_OUTPUTS: dict[str, tuple[str, ...]] = {
    "infer": (),
    "reconstruct": ("plys", "vis", "reconstruct.json"),
}


def prepare_output(path: str, *, overwrite: bool, flag: str, command: str) -> None:
    """Checks an output file before work: writable, and an earlier result there only with
    ``--overwrite`` (and then only a PLY file mvskit wrote: :func:`written_by_mvskit`)."""
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.io.ply import written_by_mvskit

    target = Path(path)
    prepare_output_file(target, overwrite=overwrite, flag=flag)
    if target.exists() and target.suffix.lower() == ".ply" and not written_by_mvskit(target):
        raise CLIError(
            f"{flag} {target}: exists and was not written by mvskit; --overwrite replaces "
            f"only mvskit's own results: choose another file",
            ExitCode.OUTPUT,
        )
