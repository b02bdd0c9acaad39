"""The `cogad` command line: one module per command group, each with add_arguments() and run().

Exit codes: 0 success; 1 unexpected internal error; 2 bad arguments; 3 bad input data or files.
"""
from __future__ import annotations

import argparse
import sys
import traceback

from cogad import __version__
from cogad.cli import bench, data, demo, evaluate, export, plan, report, train
from cogad.cli.common import DEFAULT_CHECKPOINT, EXIT_DATA, EXIT_INTERNAL, EXIT_OK, EXIT_USAGE, HELP_FORMAT, UsageError

__all__ = ["DEFAULT_CHECKPOINT", "EXIT_DATA", "EXIT_INTERNAL", "EXIT_OK", "EXIT_USAGE", "UsageError", "build_parser",
           "main"]

COMMAND_GROUPS = (data, bench, train, evaluate, plan, export, report, demo)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cogad", description="CogAD planning stack", formatter_class=HELP_FORMAT)
    parser.add_argument("--version", action="version", version=f"cogad {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for group in COMMAND_GROUPS:
        group.add_arguments(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from cogad.dataset.shards import DatasetError
    from cogad.model.checkpoint import CheckpointError
    from cogad.model.config import ConfigError
    from cogad.sim.scenes import UnknownSceneError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except CheckpointError as exc:
        print(f"cogad: checkpoint error: {exc}", file=sys.stderr)
        return EXIT_DATA
    except (UsageError, UnknownSceneError, ConfigError) as exc:
        print(f"cogad: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except DatasetError as exc:
        print(f"cogad: data error: {exc}", file=sys.stderr)
        return EXIT_DATA
    except KeyboardInterrupt:
        print("cogad: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not the user's input: say so, with the trace to report
        traceback.print_exc()
        print(f"cogad: internal error ({type(exc).__name__}: {exc}); this is a bug, not a problem with the "
              f"arguments", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
