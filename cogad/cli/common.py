"""What every command group shares: exit codes, the usage error, argument types and the defaults
that more than one command uses."""
from __future__ import annotations

import argparse

from cogad import shipped_checkpoint

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_DATA = 0, 1, 2, 3
# the stack's default shipped checkpoint (README: which, why, and how it was trained)
DEFAULT_CHECKPOINT = shipped_checkpoint()
NO_OCCUPANCY_HELP = "screen only the network's predicted agents, not also the raster's own occupancy (ablation)"
HELP_FORMAT = argparse.ArgumentDefaultsHelpFormatter


class UsageError(ValueError):
    """Arguments that cannot be used; the message says which and why."""


def add_command(subparsers, name: str, help: str, **kwargs) -> argparse.ArgumentParser:
    """A sub-command whose help shows every default."""
    return subparsers.add_parser(name, help=help, description=help, formatter_class=HELP_FORMAT, **kwargs)


def all_scenes() -> tuple[str, ...]:
    from cogad.sim.scenes import SCENES

    return tuple(SCENES)


def inference_modes() -> tuple[str, ...]:
    from cogad.intent_planner.sampling import InferenceMode

    return tuple(m.value for m in InferenceMode)


def scene_list(text: str) -> tuple[str, ...]:
    """'highway,merge' -> the scene names, each checked against the known scenes."""
    from cogad.sim.scenes import UnknownSceneError, scene_spec

    names = tuple(s.strip() for s in text.split(",") if s.strip())
    try:
        for name in names:
            scene_spec(name)
    except UnknownSceneError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return names


def seed_range(text: str) -> tuple[int, ...]:
    """'2000000-2000004' or '2000000,2000007' -> seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
                if hi < lo:
                    raise argparse.ArgumentTypeError(f"empty seed range {part!r}")
                seeds += range(lo, hi + 1)
            elif part:
                seeds.append(int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{part!r} is not a seed or a FIRST-LAST range of seeds "
                                             f"(for example 2000000-2000009)") from None
    if not seeds:
        raise argparse.ArgumentTypeError("no seeds given")
    return tuple(seeds)


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def non_negative_float(text: str) -> float:
    value = float(text)
    if not value >= 0:  # also refuses nan
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value
