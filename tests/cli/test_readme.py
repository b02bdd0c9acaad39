"""The README's Python examples run as written."""
import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_the_safety_layer_example_runs_and_says_what_it_shows():
    block = next(b for b in _blocks() if "SafetyLayer(VehicleParams(" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    traj = scope["traj"]
    assert traj.status.value == "other_candidate"
    assert [v.verdict for v in traj.verdicts] == ["refine_failed:continuations_collide_past_horizon", "selected"]


def test_the_network_example_runs_on_the_shipped_checkpoint():
    block = next(b for b in _blocks() if "load_model(cogad.shipped_checkpoint())" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    assert tuple(scope["out"].trajectories.shape) == (1, 30, 6, 6, 2)
    assert scope["plan"].shape == (1, 6, 2)


def test_every_cogad_command_in_the_readme_parses_with_the_current_flags(tmp_path, monkeypatch):
    import shlex

    from cogad.cli import build_parser

    monkeypatch.chdir(tmp_path)  # output paths are checked as they parse; nothing is written
    shell = [block.replace("\\\n", " ") for block in re.findall(r"```bash\n(.*?)```", README.read_text(), re.S)]
    commands = [line.split(" #")[0].strip() for block in shell for line in block.splitlines()
                if line.strip().startswith("cogad ")]
    commands += [part.strip() for block in shell for line in block.splitlines() if "&& cogad " in line
                 for part in line.split("&&")[1:]]
    commands = [c for c in commands if "..." not in c]  # "cogad train ... --no-mode-sharing" stands for any run
    assert len(commands) >= 15
    parser = build_parser()
    for command in commands:
        args = parser.parse_args(shlex.split(command)[1:])
        assert callable(args.func), command
