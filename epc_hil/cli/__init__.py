"""The ``epc-hil`` command line.

Every subcommand is one module of this package exposing ``add_subparser(subparsers)``,
which declares its arguments and ends with ``set_defaults(func=...)``; the entry point only
gathers them, so adding a command touches one new file.
"""

import argparse
import importlib
import os
import pkgutil
import sys

from epc_hil import __version__
from epc_hil.errors import EpcHilError


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="epc-hil",
        description="Hardware-in-the-loop emulator of an electro-pneumatic clutch actuator on CAN.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    for module in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if not module.name.startswith("_"):
            importlib.import_module(f"{__name__}.{module.name}").add_subparser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args) or 0
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (`epc-hil ... | head`); keep the interpreter's final flush quiet.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except EpcHilError as exc:
        print(f"epc-hil {args.command}: error: {exc}", file=sys.stderr)
        for note in getattr(exc, "__notes__", ()):  # a second failure on the way out
            print(f"epc-hil {args.command}: error: {note}", file=sys.stderr)
        return 1
