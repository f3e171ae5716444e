"""The ``coolingtower`` command line.

    coolingtower simulate --schedule paper --days 365 --seed 0 --out data/paper_2017.parquet
    coolingtower evaluate --baseline thermostat,constant-mid --start 2017-07-01 --days 7 --out runs/demo
    coolingtower import-log plant.csv --map plant.toml --out data/plant.parquet
    coolingtower calibrate --data data/plant.parquet --rated-fan-kw 11 --out runs/plant/calibration
"""
# (the docstring above is the description of `coolingtower --help`)

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence

import agents.cli
import coolingtower_env.cli
import surrogates.cli

PACKAGE_CLIS = (coolingtower_env.cli, surrogates.cli, agents.cli)
"""The modules whose ``COMMANDS`` make up ``coolingtower``, from the lowest package up."""

COMMAND_ORDER = ("simulate", "evaluate", "train-agent", "train-surrogate", "predict", "evaluate-surrogate",
                 "closed-loop", "benchmark", "import-log", "synthetic-plant", "calibrate", "tune", "export-policy",
                 "advise", "study")
"""The order of the subcommands in ``coolingtower --help`` and docs/guide/cli.md: the order they were
added in (truth data, baselines and agents, surrogates, benchmark, plant logs, tuning, export), the agents'
shadow mode beside its export, and the study last, kept across the packages that own them."""

REPORTED_ERRORS = (ValueError, TypeError, FileNotFoundError)
"""Errors of bad input: :func:`main` prints them as ``error: ...`` and returns 2 instead of a traceback."""


def package_commands() -> dict[str, Callable[[argparse._SubParsersAction], None]]:
    """Every package's subcommands by name (:data:`PACKAGE_CLIS`); ValueError if two packages add one name."""
    commands: dict[str, Callable[[argparse._SubParsersAction], None]] = {}
    owners: dict[str, str] = {}
    for module in PACKAGE_CLIS:
        for name, add in module.COMMANDS.items():
            if name in commands:
                raise ValueError(f"subcommand {name!r} is added by both {owners[name]} and {module.__name__}")
            commands[name], owners[name] = add, module.__name__
    return commands


def build_parser() -> argparse.ArgumentParser:
    """The ``coolingtower`` parser: every package's subcommands in :data:`COMMAND_ORDER`."""
    adders = package_commands()
    if sorted(adders) != sorted(COMMAND_ORDER):
        raise ValueError(f"COMMAND_ORDER {sorted(COMMAND_ORDER)} must name each package subcommand "
                         f"{sorted(adders)} once")
    parser = argparse.ArgumentParser(prog="coolingtower", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_ORDER:
        adders[name](commands)
    return parser


def _is_reported(error: Exception) -> bool:
    """Whether ``error`` is bad input (:data:`REPORTED_ERRORS`, or agents.run_files' refusal of an SB3 or
    torch below its safe floor). That module is looked up, not imported: it imports SB3, and only its
    own code raises its error."""
    run_files = sys.modules.get("agents.run_files")
    return isinstance(error, REPORTED_ERRORS) or (
        run_files is not None and isinstance(error, run_files.UnsafeLoaderVersionError))


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``coolingtower`` with ``argv`` (default: the process's arguments); returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            # the commands' versions are chosen here or by flags, not by gym.make calls of the user:
            # Gymnasium's "a newer version exists" is noise
            warnings.filterwarnings("ignore", message=r".*CoolingTower\w*-v\d+ is out of date")
            return args.handler(args)
    except Exception as error:
        if not _is_reported(error):
            raise
        print(f"error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
