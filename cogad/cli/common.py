"""What every command group shares: exit codes, the usage error, argument types and the defaults
that more than one command uses."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from cogad import shipped_checkpoint

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_DATA = 0, 1, 2, 3
# the stack's default shipped checkpoint (README: which, why, and how it was trained)
DEFAULT_CHECKPOINT = shipped_checkpoint()
NO_OCCUPANCY_HELP = "screen only the network's predicted agents, not also the raster's own occupancy (ablation)"
HELP_FORMAT = argparse.ArgumentDefaultsHelpFormatter
CHECKPOINT_HELP = ("the network: a checkpoint folder, or an .onnx file from `cogad export onnx`, which runs "
                   "through onnxruntime")
DEVICE_HELP = "where the network runs: auto (CUDA where there is one, else the CPU), cpu, cuda or cuda:N"
INFERENCE_MODE_HELP = ("how the plan is drawn from the intents and their trajectory modes: one of the paper's four "
                       "inference modes")
ALLOW_INCOMPLETE_HELP = "read a dataset whose generation did not finish (refused by default)"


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


def add_network_arguments(parser: argparse.ArgumentParser) -> None:
    """--checkpoint and --device, named and explained alike wherever the network runs."""
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help=CHECKPOINT_HELP)
    parser.add_argument("--device", default="auto", help=DEVICE_HELP)


def add_inference_mode_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--inference-mode", default="deterministic", choices=inference_modes(),
                        help=INFERENCE_MODE_HELP)


def _check_writable_place(path: Path, what: str) -> None:
    """The nearest existing folder on the way to path is a folder this process may write in."""
    ancestor = path
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: {ancestor} is a file, so no {what} can be made under it")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{path}: no permission to write in {ancestor}; choose another place")


def output_file(text: str) -> Path:
    """An output file's path, checked before any work starts: not a folder, and writable."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a folder; give a file name (for example {path / 'out.json'})")
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{path} exists and may not be written; choose another file")
    _check_writable_place(path.parent, "file")
    return path


def output_folder(text: str) -> Path:
    """An output folder's path, checked before any work starts: not a file, and writable."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a file; give a folder")
    _check_writable_place(path, "folder")
    return path
