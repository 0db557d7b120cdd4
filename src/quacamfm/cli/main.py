"""Entry point of the ``quacamfm`` command.

Each subcommand lives in its own module ``quacamfm.cli.<name>`` exposing
``add_parser(subparsers) -> argparse.ArgumentParser`` and ``run(args) -> int``.
Register a new one by adding its module name to ``SUBCOMMANDS``. Every module is imported
when the parser is built, so each keeps its heavy imports (torch models, pycolmap, cv2) inside
its ``run`` function. This module sets ``OMP_WAIT_POLICY=PASSIVE`` (unless set) before
anything loads OpenMP.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# before torch or any other OpenMP library is loaded (it has no effect once libgomp is): idle
# OpenMP threads sleep instead of spinning, which makes learned matching on a shared CPU much
# faster; an explicit OMP_WAIT_POLICY in the environment wins
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

#: subcommand name -> module under ``quacamfm.cli``
SUBCOMMANDS: dict[str, str] = {
    "convert": "convert",
    "score": "score",
    "synth": "synth",
    "train": "train",
    "eval": "eval",
    "bench": "bench",
    "predict": "predict",
    "demo": "demo",
    "export": "export",
    "methods": "methods",
    "spread": "spread",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quacamfm",
        description="Sparse-view camera pose estimation with quaternion-constrained flow matching.",
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in SUBCOMMANDS.values():
        mod = importlib.import_module(f"quacamfm.cli.{module}")
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        from quacamfm import __version__

        print(__version__)
        return 0
    if not getattr(args, "_run", None):
        parser.print_help()
        return 1
    try:
        return int(args._run(args) or 0)
    except (ValueError, OSError, RuntimeError) as exc:  # user-facing errors
        if getattr(args, "debug", False):
            raise
        _close_progress_bars()
        print(f"quacamfm {args.command}: error: {_message(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if getattr(args, "debug", False):
            raise
        _close_progress_bars()
        print(f"quacamfm {args.command}: interrupted", file=sys.stderr)
        return 130


def _close_progress_bars() -> None:
    """Finish the progress bars a failed command left open, so the error gets its own line."""
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ()) or ()):
        bar.close()


def _message(exc: BaseException) -> str:
    """One line for the user; an OSError (permission denied, disk full, ...) names its file."""
    if isinstance(exc, OSError) and not isinstance(exc, FileNotFoundError) and exc.strerror:
        where = f": {exc.filename}" if exc.filename else ""
        return f"{exc.strerror}{where}"
    return str(exc)


if __name__ == "__main__":
    sys.exit(main())
