"""The examples run as a user runs them, and say what they claim."""
import runpy
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _main(name: str):
    return runpy.run_path(str(EXAMPLES / name), run_name="example")["main"]


def test_the_safety_layer_behind_any_planner_passes_the_parked_car_by_the_lane_change():
    result = _main("safety_filter_any_planner.py")()
    # keeping the lane and slowing down both reach the parked car; the lane change is refined as
    # clear as it was planned (it used to be refused for passing nearer after smoothing)
    assert result["verdicts"] == ["collision", "selected", "collision"] and result["status"] == "refined_nominal"
    points = result["autoware"]["points"]
    assert len(points) >= 100 and points[-1]["time_from_start"]["sec"] == 5


def test_the_network_through_the_safety_layer_gives_a_five_second_hand_off():
    result = _main("network_through_the_safety_layer.py")("merge", 2_000_000)
    assert result["raw"].shape == (6, 2) and np.isfinite(result["raw"]).all()
    assert result["handoff_t"][-1] >= 5.0 - 1e-9 and result["status"]


def test_raw_against_refined_draws_its_figure(tmp_path):
    out = _main("compare_raw_and_refined.py")(str(tmp_path / "raw_vs_refined.png"))
    assert Path(out).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and Path(out).stat().st_size > 20_000


def test_a_controller_fed_tick_by_tick_slows_behind_the_slower_car():
    result = _main("feed_a_controller.py")()
    assert len(result["statuses"]) == 40 and "fallback" not in result["statuses"]
    assert min(result["gaps"]) - 4.5 > 5.0  # bumper to bumper, never closer than 5 m
    assert result["speeds"][-1] < 16.0 < result["speeds"][0]  # from 20 m/s toward the lead's 12
    assert result["autoware"]["header"]["frame_id"] == "map" and len(result["autoware"]["points"]) == 101
