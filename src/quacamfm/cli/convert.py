"""``quacamfm convert SRC DST``: convert camera files between formats (see ``quacamfm.io``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from quacamfm.io import READ_FORMATS, WRITE_FORMATS, read_cameras, write_cameras
from quacamfm.outputs import OutputError, check_not_input, check_writable

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "convert",
        help="convert camera files (COLMAP, transforms.json, npz, quacamfm json, RE10K, CO3D)",
        description="Read cameras from SRC (format detected from the path and content) and "
                    "write them to DST. Formats: " + ", ".join(READ_FORMATS) + " (read); "
                    + ", ".join(WRITE_FORMATS) + " (write).",
    )
    p.add_argument("src", help="camera file or folder to read")
    p.add_argument("dst", help="file or folder to write")
    p.add_argument("--to", choices=WRITE_FORMATS, default=None,
                   help="output format (default: from DST: folder -> colmap, transforms.json, "
                        "*.json -> json, *.npz -> npz, *.txt -> re10k)")
    p.add_argument("--from", dest="src_format", choices=READ_FORMATS, default=None,
                   help="input format (default: detected)")
    p.add_argument("--sequence", default=None, help="CO3D sequence name (frame_annotations.jgz)")
    p.add_argument("--image-hw", nargs=2, type=float, metavar=("H", "W"), default=None,
                   help="image size in pixels for formats that lack it (npz, re10k)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing DST (refused otherwise); DST may never be SRC, "
                   "contain it or lie inside it")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    return p


def _check_dst(args: argparse.Namespace) -> None:
    dst = Path(args.dst)
    check_not_input(dst, [args.src], "DST")
    check_writable(dst, "DST")
    target = dst / "gt_cameras.npz" if dst.is_dir() and args.to == "npz" else dst
    held = target.is_file() or (target.is_dir() and any(target.iterdir()))
    if held and not args.overwrite:
        raise OutputError(f"DST {target} exists; pass --overwrite to replace it, or choose "
                          "another destination")


def run(args: argparse.Namespace) -> int:
    _check_dst(args)
    named = read_cameras(args.src, fmt=args.src_format,
                         image_hw=tuple(args.image_hw) if args.image_hw else None,
                         sequence=args.sequence)
    out = write_cameras(args.dst, named, fmt=args.to)
    src_fmt = named.meta.get("source_format", "?")
    print(f"read {len(named)} cameras ({src_fmt}) from {args.src}; wrote {out}")
    return 0
