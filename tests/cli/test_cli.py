import json

import pytest

from cogad.cli import EXIT_DATA, EXIT_INTERNAL, EXIT_OK, EXIT_USAGE, main


def test_help_on_every_subcommand(capsys):
    for argv in (["--help"], ["data", "--help"], ["data", "generate", "--help"], ["data", "stats", "--help"],
                 ["data", "show", "--help"], ["bench", "data", "--help"], ["demo", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
        assert "usage: cogad" in capsys.readouterr().out


def test_unknown_scene_exits_2_listing_valid(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["data", "generate", "--out", "x", "--scenes", "highway,parking"])
    assert exc.value.code == EXIT_USAGE
    assert "valid scenes: highway, merge, roundabout, intersection, exit" in capsys.readouterr().err


def test_missing_dataset_exits_3(tmp_path, capsys):
    assert main(["data", "stats", str(tmp_path / "none")]) == EXIT_DATA
    assert "no manifest" in capsys.readouterr().err


def test_generate_stats_show_end_to_end(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "generate", "--out", str(out), "--scenes", "merge", "--train", "1", "--val", "0", "--test", "1",
                 "--workers", "1", "--quiet"]) == EXIT_OK
    assert "train: 21 samples from 1 episodes" in capsys.readouterr().out
    assert main(["data", "stats", "--data", str(out), "--verify", "--out", str(tmp_path / "s.json")]) == EXIT_OK
    assert "train: 17 files checked, every sha256 matches (21 samples)" in capsys.readouterr().out
    assert main(["data", "stats", str(out), "--data", str(out)]) == EXIT_USAGE  # named twice
    assert main(["bench", "stack", "--seed", "5"]) == EXIT_USAGE  # a training seed
    stats = json.loads((tmp_path / "s.json").read_text())
    assert stats["train"]["samples"] == 21 and sum(stats["train"]["scene_by_command"]["merge"].values()) == 21
    png = tmp_path / "s.png"
    assert main(["data", "show", "--data", str(out), "--split", "train", "--index", "3", "--out", str(png)]) == EXIT_OK
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert main(["data", "show", str(out), "--split", "train", "--index", "999"]) == EXIT_USAGE
    assert "out of range" in capsys.readouterr().err


def test_help_on_network_and_safety_subcommands(capsys):
    for argv in (["train", "--help"], ["eval", "open-loop", "--help"], ["plan", "--help"], ["bench", "safety", "--help"],
                 ["bench", "model", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
        assert "usage: cogad" in capsys.readouterr().out


def test_missing_checkpoint_exits_3_naming_the_file(tmp_path, capsys):
    assert main(["eval", "open-loop", "--checkpoint", str(tmp_path / "nothing"), "--data", str(tmp_path)]) == EXIT_DATA
    assert "config.json is missing" in capsys.readouterr().err


def test_train_with_bad_model_config_exits_2(tmp_path, capsys):
    cfg = tmp_path / "m.json"
    cfg.write_text('{"dim": 30}')
    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "run"), "--model-config", str(cfg)]) == EXIT_USAGE
    assert "dim" in capsys.readouterr().err


def test_version_and_defaults_in_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("cogad ")
    with pytest.raises(SystemExit):
        main(["eval", "closed-loop", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "(default: 2000000-2000001)" in out and "{deterministic,intent-sampling,trajectory-sampling,dual-sampling}" in out


def test_an_internal_error_is_not_reported_as_a_usage_error(monkeypatch, capsys):
    import cogad.cli.data as data

    def broken(*args, **kwargs):
        raise ValueError("operands could not be broadcast together")

    monkeypatch.setattr(data, "dataset_stats", broken)
    assert main(["data", "stats", "anything"]) == EXIT_INTERNAL
    err = capsys.readouterr().err
    assert "internal error" in err and "bug" in err


def _every_option(parser, path=()):
    """(command path, action) of every option of every sub-command."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _every_option(sub, path + (name,))
        elif not isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            yield path, action


def test_every_option_of_every_command_has_help_and_one_name_per_concept():
    from cogad.cli import build_parser

    options = list(_every_option(build_parser()))
    assert len(options) > 80
    missing = [(" ".join(path), action.dest) for path, action in options if not (action.help or "").strip()]
    assert not missing
    names = {flag for _, action in options for flag in action.option_strings}
    # one name per concept: outputs are --out, the inference mode is --inference-mode
    assert not names & {"--json", "--markdown", "--mode"}
    networked = [path for path, action in options if action.dest == "checkpoint"]
    assert {("plan",), ("eval", "open-loop"), ("eval", "closed-loop"), ("bench", "stack"), ("demo",)} <= set(networked)
    with_device = {path for path, action in options if action.dest == "device"}
    assert set(networked) - {("export", "onnx")} <= with_device and ("bench", "model") in with_device


def _run_exit(argv) -> int:
    """main()'s exit code, whether argparse exits or main returns."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_output_paths_are_checked_before_any_work(tmp_path, capsys):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    for argv in (["data", "generate", "--out", str(a_file), "--train", "1"],
                 ["eval", "closed-loop", "--out", str(a_file / "under")],
                 ["plan", "--data", str(tmp_path), "--out", str(tmp_path)],
                 ["eval", "open-loop", "--data", str(tmp_path), "--out", str(tmp_path)],
                 ["bench", "model", "--out", str(tmp_path)],
                 ["train", "--data", str(tmp_path), "--out", str(a_file)]):
        assert _run_exit(argv) == EXIT_USAGE, argv
        err = capsys.readouterr().err
        assert "is a folder" in err or "is a file" in err, argv


def test_partial_and_empty_datasets_are_refused_by_name(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "generate", "--out", str(out), "--scenes", "merge", "--train", "1", "--val", "0", "--test", "0",
                 "--workers", "1", "--quiet"]) == EXIT_OK
    assert main(["data", "show", "--data", str(out), "--split", "test", "--out", str(tmp_path / "s.png")]) == EXIT_DATA
    assert "no split 'test'; it has train" in capsys.readouterr().err
    manifest = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**manifest, "complete": False}))
    assert main(["data", "stats", "--data", str(out)]) == EXIT_DATA
    assert "--allow-incomplete" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="incomplete"):
        assert main(["data", "stats", "--data", str(out), "--allow-incomplete"]) == EXIT_OK
    # every episode kept out: the split is there, with nothing in it
    manifest["splits"]["train"]["samples"] = 0
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert main(["data", "stats", "--data", str(out)]) == EXIT_DATA
    assert "holds no samples" in capsys.readouterr().err
    assert main(["train", "--data", str(out), "--out", str(tmp_path / "run")]) == EXIT_DATA
    assert "split 'train' holds no samples" in capsys.readouterr().err


def test_a_device_this_machine_cannot_name_is_a_usage_error(tmp_path, capsys):
    assert _run_exit(["eval", "open-loop", "--data", str(tmp_path), "--device", "tpu"]) == EXIT_USAGE
    assert "auto, cpu, cuda or cuda:N" in capsys.readouterr().err


def test_train_route_frame_implies_the_route_points():
    from cogad.cli.train import model_config

    framed = model_config("small", route_frame=True)
    assert framed.route_points_input and framed.route_frame_plans
    pointed = model_config("small", route_points=True)
    assert pointed.route_points_input and not pointed.route_frame_plans


def test_a_nonsensical_stop_noise_is_refused_by_name(tmp_path, capsys):
    assert _run_exit(["data", "generate", "--out", str(tmp_path / "ds"), "--train", "1", "--stop-noise", "0.5",
                      "--quiet"]) == EXIT_USAGE
    assert "forced stop must be due by >= 1 s" in capsys.readouterr().err
