"""`cogad export`: the network for deployment outside torch."""
from __future__ import annotations

from pathlib import Path

from cogad.cli.common import DEFAULT_CHECKPOINT, EXIT_OK, UsageError, add_command, output_file

CHECK_BATCH = 3  # the faithfulness check runs at a batch size other than the traced one


def export_onnx_file(checkpoint: str | Path = DEFAULT_CHECKPOINT, out: str | Path = "cogad.onnx") -> Path:
    """Exports the checkpoint's network, then checks onnxruntime's answer against torch's on random
    inputs; returns the file."""
    from cogad.model.checkpoint import CheckpointError, load_model
    from cogad.model.onnx import TOLERANCE, OnnxNetwork, example_inputs, export_onnx, largest_deviation

    if Path(out).suffix != ".onnx":
        raise UsageError(f"--out {out}: name the file *.onnx, the suffix by which --checkpoint tells an export from a "
                         f"checkpoint folder")
    path = export_onnx(checkpoint, out)
    network = OnnxNetwork(path)
    model, _ = load_model(checkpoint)
    name, ratio = largest_deviation(network, model, example_inputs(model.config, CHECK_BATCH, seed=1))
    if ratio > 1.0:
        raise CheckpointError(f"{path}: onnxruntime differs from torch by more than {TOLERANCE:g} of the output's scale on {name} "
                              f"({ratio:.2f}x the tolerance); the export is not faithful, do not deploy it")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB; inputs {', '.join(network.inputs)}); onnxruntime "
          f"matches torch within {TOLERANCE:g} of each output's scale (worst output {name} at {ratio:.2f} of that)")
    return path


def run_onnx(args) -> int:
    export_onnx_file(args.checkpoint, args.out)
    return EXIT_OK


def add_arguments(subparsers) -> None:
    ex = add_command(subparsers, "export", "the network for deployment").add_subparsers(dest="export_command",
                                                                                      required=True)
    onnx = add_command(ex, "onnx", "write the network as one ONNX file (torch.onnx's dynamo exporter, dynamic batch), "
                                   "checked against torch in onnxruntime; `--checkpoint FILE.onnx` runs it in the stack")
    onnx.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="checkpoint folder to export")
    onnx.add_argument("--out", type=output_file, default="cogad.onnx", help="ONNX file to write (name it *.onnx)")
    onnx.set_defaults(func=run_onnx)
