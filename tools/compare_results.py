"""Compare two result folders or JSON files of the stack (open-loop, closed-loop, plan), number by
number, leaving out what measures the machine rather than the method: wall-clock timings and paths.

    python tools/compare_results.py BEFORE AFTER [--tolerance 0]

Used to show that a change which should not alter behaviour (a refactor, a move) gives identical
results: exit 0 when every compared value is equal (within --tolerance, absolute), 1 otherwise,
with each difference listed. Folders are compared file by file over their *.json files.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

# keys whose values are wall-clock measurements or locations, not results
IGNORED_KEYS = {"latency_ms", "safety_latency_ms", "timings_s", "tick_p99_ms", "network_ms_per_sample_batched",
                "seconds", "checkpoint", "data", "record"}


def differences(before, after, where: str = "", tolerance: float = 0.0) -> list[str]:
    """Every place where two JSON values differ, as 'path: before != after'."""
    if isinstance(before, dict) and isinstance(after, dict):
        out = []
        for key in sorted(set(before) | set(after)):
            if key in IGNORED_KEYS:
                continue
            if key not in before or key not in after:
                out.append(f"{where}/{key}: only in {'after' if key not in before else 'before'}")
                continue
            out += differences(before[key], after[key], f"{where}/{key}", tolerance)
        return out
    if isinstance(before, list) and isinstance(after, list):
        if len(before) != len(after):
            return [f"{where}: {len(before)} items != {len(after)} items"]
        return [d for k, (b, a) in enumerate(zip(before, after)) for d in differences(b, a, f"{where}[{k}]", tolerance)]
    if isinstance(before, (int, float)) and isinstance(after, (int, float)) and not isinstance(before, bool):
        if math.isnan(before) and math.isnan(after):
            return []
        if before == after or abs(before - after) <= tolerance:
            return []
        return [f"{where}: {before!r} != {after!r}"]
    return [] if before == after else [f"{where}: {before!r} != {after!r}"]


def json_files(root: Path) -> dict[str, Path]:
    if root.is_file():
        return {root.name: root}
    return {str(p.relative_to(root)): p for p in sorted(root.rglob("*.json"))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("before", type=Path, help="a JSON file or a folder of them")
    parser.add_argument("after", type=Path, help="the same, from the run to compare")
    parser.add_argument("--tolerance", type=float, default=0.0, help="absolute tolerance on numbers")
    args = parser.parse_args(argv)
    for path in (args.before, args.after):
        if not path.exists():
            parser.error(f"{path} does not exist")
    if args.before.is_file() and args.after.is_file():  # two files: compared whatever their names
        old, new = {args.after.name: args.before}, {args.after.name: args.after}
    else:
        old, new = json_files(args.before), json_files(args.after)
    problems = [f"{name}: missing in {args.after}" for name in sorted(set(old) - set(new))]
    problems += [f"{name}: not in {args.before}" for name in sorted(set(new) - set(old))]
    compared = 0
    for name in sorted(set(old) & set(new)):
        found = differences(json.loads(old[name].read_text()), json.loads(new[name].read_text()),
                            tolerance=args.tolerance)
        problems += [f"{name}{d}" for d in found]
        compared += 1
    for line in problems[:200]:
        print(line)
    if len(problems) > 200:
        print(f"... and {len(problems) - 200} more")
    print(f"{compared} files compared, {len(problems)} differences")
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
