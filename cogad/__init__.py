"""CogAD: hierarchical perception and planning for autonomous driving, with a torch-free safety layer.

This package is the composition root. The network's parts and the safety layer live in folders of
their own at the top of the repository and install as subpackages of this namespace:
`cogad.perception`, `cogad.intent_planner`, `cogad.trajectory_planner` (torch) and `cogad.safety`
(numpy only). The rest is one subpackage per job:

  sim/         the highway-env edge: scenes, frames, road map, BEV sensor, recorder, closed-loop driving
  dataset/     the sample format, shards, the generator and the torch reader
  model/       the CogAD assembly, its config, losses and checkpoints
  training/    the trainer (resumable, DDP)
  stack/       the network's output as safety inputs, the sensor occupancy, the composed planner
  evaluation/  open_loop/ and closed_loop/
  figures/     the BEV figures and the Markdown report
  cli/         the `cogad` command, one module per command group

Imports run one way: sim <- dataset <- model <- training; stack, evaluation, figures and cli sit on
top. Nothing below cogad (perception, intent_planner, trajectory_planner, safety) imports it.
"""

from pathlib import Path

__version__ = "0.1.0"

# the checkpoints shipped inside the package; the first is the stack's default (see the README)
SHIPPED_CHECKPOINTS = ("small-ego-route-frame", "small", "small-ego-motion", "small-route-frame")


def source_digest() -> str:
    """sha256 of every Python source file of the package and its subpackages (paths and contents):
    what a cached result names as the code it came from, so that a change to the code, not only to
    the version number, invalidates it."""
    import hashlib
    import importlib

    digest = hashlib.sha256()
    for name in ("cogad", "cogad.perception", "cogad.intent_planner", "cogad.trajectory_planner", "cogad.safety",
                 "cogad.benchmarks"):
        folder = Path(importlib.import_module(name).__file__).resolve().parent
        for path in sorted(folder.rglob("*.py")):
            if name == "cogad" and path.relative_to(folder).parts[0] in ("perception", "intent_planner",
                                                                         "trajectory_planner", "safety", "benchmarks"):
                continue  # an installed wheel nests the subpackages: each is read once, under its own name
            digest.update(f"{name}:{path.relative_to(folder).as_posix()}".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def shipped_checkpoint(name: str | None = None) -> Path:
    """The folder of a shipped checkpoint (`cogad.model.checkpoint.load_model` reads it): the
    default one, or `name` from SHIPPED_CHECKPOINTS."""
    name = SHIPPED_CHECKPOINTS[0] if name is None else name
    if name not in SHIPPED_CHECKPOINTS:
        raise ValueError(f"no shipped checkpoint {name!r}; shipped: {', '.join(SHIPPED_CHECKPOINTS)}")
    return Path(__file__).resolve().parent / "checkpoints" / name
