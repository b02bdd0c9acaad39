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
    assert [v.verdict for v in traj.verdicts] == ["refine_failed:refined_collides", "selected"]


def test_the_network_example_runs_on_the_shipped_checkpoint():
    block = next(b for b in _blocks() if "load_model(cogad.shipped_checkpoint())" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    assert tuple(scope["out"].trajectories.shape) == (1, 30, 6, 6, 2)
    assert scope["plan"].shape == (1, 6, 2)
