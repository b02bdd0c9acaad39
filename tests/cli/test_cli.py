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
    assert main(["data", "stats", "--data", str(out), "--verify", "--json", str(tmp_path / "s.json")]) == EXIT_OK
    assert "every shard's checksum verified" in capsys.readouterr().out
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
