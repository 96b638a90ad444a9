"""``occjax`` command line. Each subcommand is a module in this package exposing
``register(subparsers)``; modules are discovered automatically, so a stage adds its command by
adding a file here.

Exit statuses (all commands): 0 success; 1 error (bad input, missing file: the message names it);
2 usage error; 3 the command ran but produced no result (nothing decoded or located, a failed
recording in ``fit``)."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

DESCRIPTION = (
    "Camera-based visible-light positioning: LEDs broadcast IDs with 2FSOOK (or tones), a rolling-shutter\n"
    "camera sees striped discs; occjax decodes the IDs and image points and solves the camera position,\n"
    "attitude and focal length with uncertainties."
)
EPILOG = """typical use:
  occjax demo                                   the pipeline on the shipped recording
  occjax simulate --frames 36 --out rec/        a rendered recording with truth
  occjax import --photos 'IMG_*.jpg' --leds leds.csv --out rec/   a phone capture (docs/import.md)
  occjax decode rec/ ; occjax locate rec/       IDs and image points; position per frame
  occjax calibrate rec/ --out phone.json        focal length from tilted captures
  occjax COMMAND --help                         the options of one command

exit status: 0 success, 1 error (the message names the file/field), 2 usage error,
3 ran but produced no result (nothing decoded or located, a failed recording).
docs: README.md, docs/tutorial.md (Python API), docs/recording-format.md, docs/import.md."""
EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_NO_RESULT = 0, 1, 2, 3


def refuse_existing(path, overwrite: bool) -> None:
    """Output folders: fail early (before any work) with the CLI's own flag in the message."""
    from pathlib import Path

    if Path(path).exists() and not overwrite:
        raise FileExistsError(f"{path} exists: pass --overwrite to replace it")


def build_parser() -> argparse.ArgumentParser:
    from occjax import __version__

    parser = argparse.ArgumentParser(
        prog="occjax",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"occjax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f"occjax {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
