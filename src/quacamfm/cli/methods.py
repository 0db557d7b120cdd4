"""``quacamfm methods``: the method catalog, one line per method (``--method`` of eval, predict,
bench, demo and train takes ``[LABEL=]NAME[:ARG]`` with NAME from this list)."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    return subparsers.add_parser(
        "methods", help="list the method catalog (names for --method)",
        description="Every method of the catalog, one line each: how to name it in --method "
        "([LABEL=]NAME[:ARG]), what it is, whether it trains and which optional extra it needs.")


def run(args: argparse.Namespace) -> int:
    from quacamfm.methods import describe_methods

    print(describe_methods())
    return 0
