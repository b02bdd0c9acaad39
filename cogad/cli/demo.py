"""`cogad demo`: the main job on the embedded default."""
from __future__ import annotations

from pathlib import Path

from cogad.cli.common import DEFAULT_CHECKPOINT, EXIT_OK, add_command, add_network_arguments, all_scenes, output_folder, positive_int
from cogad.cli.data import dataset_stats, generate_dataset, show_sample
from cogad.cli.evaluate import eval_closed_loop, eval_open_loop
from cogad.cli.plan import plan_sample
from cogad.cli.report import make_report
from cogad.dataset.generate import default_seed_ranges

DEMO_SEED = 2_000_000  # the first test seed: never trained on
# every closed-loop planner but expert-safe, whose rollout of the road each tick would double the
# demo's time (`cogad eval closed-loop` runs it)
DEMO_PLANNERS = ("expert", "constant-velocity", "constant-velocity-safe", "cogad-raw", "cogad-safe")


def demo(out: str | Path = "out/demo", episodes: int = 1, index: int = 10, checkpoint: str | Path = DEFAULT_CHECKPOINT,
         workers: int = 2, device: str = "auto") -> Path:
    """A fresh highway-env test set (seeds no training run saw), its statistics, the shipped
    checkpoint's open-loop figures (raw and refined) beside the constant-velocity baseline, one sample
    planned end to end and drawn, one closed-loop episode per scene with every planner, and the
    Markdown report. Returns the output folder."""
    out = Path(out)
    dataset = generate_dataset(out / "dataset", all_scenes(), default_seed_ranges({"test": episodes}),
                               episodes_per_shard=1, workers=workers)
    dataset_stats(dataset, verify=True, out=out / "stats.json")
    show_sample(dataset, "test", index, out / "sample.png")
    eval_open_loop(dataset, checkpoint, out=out / "open_loop.json", quiet=True, device=device)
    plan_sample(dataset, "test", index, checkpoint, boundaries="ground-truth", out=out / "plan.json",
                figure=out / "plan.png", device=device)
    eval_closed_loop((DEMO_SEED,), out / "closed_loop", planners=DEMO_PLANNERS, checkpoint=checkpoint, workers=workers,
                     record=1, device=device)
    make_report(out / "report", out / "open_loop.json", out / "closed_loop" / "summary.json", (out / "plan.json",))
    print(f"demo outputs in {out}: dataset/, stats.json, sample.png, open_loop.json, plan.json, plan.png, "
          f"closed_loop/ (episode JSON, GIFs, summary.json), report/report.md")
    return out


def run(args) -> int:
    demo(args.out, args.episodes, args.index, args.checkpoint, args.workers, args.device)
    return EXIT_OK


def add_arguments(subparsers) -> None:
    d = add_command(subparsers, "demo", "the main job: fresh test data, open-loop figures of the shipped checkpoint, "
                                         "one sample planned through the safety layer, closed-loop episodes, report")
    d.add_argument("--out", type=output_folder, default="out/demo", help="output folder")
    d.add_argument("--episodes", type=positive_int, default=1, help="test episodes per scene")
    d.add_argument("--index", type=int, default=10, help="test sample to render and plan")
    add_network_arguments(d)
    d.add_argument("--workers", type=positive_int, default=2, help="worker processes")
    d.set_defaults(func=run)
