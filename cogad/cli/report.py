"""`cogad report`: the evaluation's JSON as a Markdown report with figures."""
from __future__ import annotations

from pathlib import Path

from cogad.cli.common import EXIT_OK, UsageError, add_command, output_folder


def make_report(out: str | Path, open_loop: str | Path | None = None, closed_loop: str | Path | None = None,
                plans: tuple[str | Path, ...] = ()) -> Path:
    from cogad.figures.report import write_report

    if not (open_loop or closed_loop or plans):
        raise UsageError("give at least one of --open-loop, --closed-loop, --plan")
    for path in [open_loop, closed_loop, *plans]:
        if path and not Path(path).exists():
            raise UsageError(f"{path} does not exist; write it with cogad eval open-loop/closed-loop or cogad plan")
    path = write_report(out, open_loop, closed_loop, tuple(plans))
    print(f"wrote {path}")
    return path


def run(args) -> int:
    make_report(args.out, args.open_loop, args.closed_loop, tuple(args.plan))
    return EXIT_OK


def add_arguments(subparsers) -> None:
    rp = add_command(subparsers, "report", "evaluation JSON to a Markdown report with figures")
    rp.add_argument("--open-loop", default=None, help="JSON from cogad eval open-loop --out")
    rp.add_argument("--closed-loop", default=None, help="summary.json from cogad eval closed-loop")
    rp.add_argument("--plan", action="append", default=[], help="JSON from cogad plan (its --figure PNG beside it)")
    rp.add_argument("--out", type=output_folder, default="out/report", help="report folder")
    rp.set_defaults(func=run)
