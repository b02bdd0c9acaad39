"""The open-loop evaluator end to end on a tiny dataset (raw, refined and baseline), and the report."""
import json

import numpy as np

from cogad.model.checkpoint import save_checkpoint
from cogad.cli import EXIT_OK, main
from cogad.evaluation.open_loop.evaluator import (evaluate, format_per_scene, format_table, kinematic_intent_hits,
                                                  per_scene_scores)
from cogad.model.network import CogAD
from cogad.safety.config import SafetyConfig
from cogad.safety.pipeline import SafetyLayer

from tests.model.batches import tiny_config


def test_open_loop_with_refinement_and_the_report(tiny_dataset, tmp_path, capsys):
    model = CogAD(tiny_config())
    result = evaluate(model, tiny_dataset, "test", max_samples=8, progress=False,
                      safety=SafetyLayer(config=SafetyConfig(time_budget_s=5.0)))
    assert set(result["planners"]) == {"cogad", "cogad_refined", "constant_velocity", "constant_velocity_raster_speed"}
    for metrics in result["planners"].values():
        assert set(metrics) == {"stp3", "uniad"}
        assert set(metrics["stp3"]["l2_m"]) == {"1s", "2s", "3s", "avg"}
    refinement = result["refinement"]
    assert sum(refinement["statuses"].values()) == result["samples"] == 8
    assert 0.0 <= refinement["feasibility"]["refined"]["within_bounds"] <= 1.0
    assert "cogad_refined" in format_table(result)
    assert sum(r["samples"] for r in result["per_scene"].values()) == 8
    assert "per scene" in format_table(result)
    for name in ("constant_velocity", "extrapolated_motion"):
        assert 0.0 <= result["intent"]["baselines_top1"][name] <= 1.0
        assert f"the anchor nearest {name}" in format_table(result)
        assert all(name in r["intent_baselines_top1"] for r in result["per_scene"].values())

    ckpt = tmp_path / "ckpt"
    save_checkpoint(ckpt, model)
    assert main(["eval", "open-loop", "--checkpoint", str(ckpt), "--data", str(tiny_dataset), "--max-samples", "4",
                 "--out", str(tmp_path / "ol.json"), "--quiet"]) == EXIT_OK
    assert main(["plan", "--checkpoint", str(ckpt), "--data", str(tiny_dataset), "--index", "2",
                 "--out", str(tmp_path / "plan.json"), "--figure", str(tmp_path / "plan.png")]) == EXIT_OK
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert len(plan["raw"]["xy"]) == 6 and plan["handoff"]["t"][-1] >= 5.0
    closed = _closed_loop_run(tmp_path / "closed")
    assert main(["report", "--open-loop", str(tmp_path / "ol.json"), "--plan", str(tmp_path / "plan.json"),
                 "--closed-loop", str(closed), "--out", str(tmp_path / "report")]) == EXIT_OK
    text = (tmp_path / "report" / "report.md").read_text()
    assert "## Open loop" in text and "figures/plan_1.png" in text and "figures/profiles_1.png" in text
    assert (tmp_path / "report" / "figures" / "profiles_1.png").stat().st_size > 10_000
    _assert_renders(text, tmp_path / "report")
    assert main(["report", "--out", str(tmp_path / "r2")]) == 2
    capsys.readouterr()


def test_each_scene_is_scored_on_its_own_samples():
    """Two scenes, one planned exactly and one 2 m to the side: the per-scene L2 tells them apart
    where the split's average (1 m) would hide both, and each scene's intent accuracy is its own."""
    steps = 6
    t = np.arange(1, steps + 1) * 0.5
    truth = np.zeros((4, steps, 3))
    truth[..., 0] = 10.0 * t
    plan = truth[..., :2].copy()
    plan[2:, :, 1] += 2.0  # the last two samples (scene 3, intersection) are off by 2 m
    arrays = {"ego_future": truth, "ego_future_mask": np.ones((4, steps), bool),
              "agents": np.zeros((4, 1, 7)), "agent_future": np.zeros((4, 1, steps, 3)),
              "agent_future_mask": np.zeros((4, 1, steps), bool), "scene": np.array([0, 0, 3, 3])}
    scores = per_scene_scores([("cogad", plan), ("constant_velocity", truth[..., :2])], arrays,
                              np.array([True, True, False, True]), np.ones(4, bool))
    assert list(scores) == ["highway", "intersection"]
    assert scores["highway"]["planners"]["cogad"]["l2_m"]["3s"] == 0.0
    assert abs(scores["intersection"]["planners"]["cogad"]["l2_m"]["3s"] - 2.0) < 1e-9
    assert scores["highway"]["intent_top1"] == 1.0 and scores["intersection"]["intent_top1"] == 0.5
    assert scores["intersection"]["samples"] == 2
    table = format_per_scene({"per_scene": scores})
    assert any(line.startswith("| intersection | 2 | 2.000 | 0.000 |") for line in table)


def test_the_intent_baselines_pick_the_anchor_nearest_each_kinematic_guess():
    """Anchors straight ahead at 5, 10, 15 and 20 m/s. A car at 10 m/s holding its speed is nearest the
    10 m/s anchor for both guesses; one at 10 m/s accelerating at 3.4 m/s^2 is nearest the 15 m/s anchor
    by the extrapolation, which keeps the acceleration, and the 10 m/s one by constant velocity."""
    import torch

    t = torch.arange(1, 7) * 0.5
    anchors = torch.stack([torch.stack([v * t, torch.zeros(6)], -1) for v in (5.0, 10.0, 15.0, 20.0)])
    ego_state = torch.tensor([[10.0, 0.0, 0.0], [10.0, 3.4, 0.0]])
    hits = kinematic_intent_hits(tiny_config(), anchors, ego_state, torch.zeros(2, 4, 2), torch.tensor([1, 2]))
    assert hits["constant_velocity"].tolist() == [True, False]
    assert hits["extrapolated_motion"].tolist() == [True, True]
    assert "motion_along_route" not in hits  # an ego-frame network's anchors are not along the route
    # in the route frame a turning car's yaw rate bends the extrapolation off the anchors, which keep
    # to the route; along the route it still picks the 10 m/s anchor
    turning = torch.tensor([[10.0, 0.0, 1.0]])  # a 10 m circle: by 3 s it has turned back
    straight_route = torch.stack([torch.tensor([10.0, 20.0, 40.0, 60.0]), torch.zeros(4)], -1)[None]
    framed = kinematic_intent_hits(tiny_config(route_points_input=True, route_frame_plans=True), anchors, turning,
                                   straight_route, torch.tensor([1]))
    assert framed["motion_along_route"].tolist() == [True]
    assert framed["extrapolated_motion"].tolist() == [False]


def _closed_loop_run(folder):
    """A closed-loop summary.json as `cogad eval closed-loop` writes it (two short episodes, one
    without traffic to measure efficiency against), with a GIF beside it."""
    from PIL import Image

    from cogad.dataset.shards import write_json_atomic
    from cogad.evaluation.closed_loop.runner import METRICS, summarise

    def episode(planner, efficiency):
        values = {m: 0.5 for m in METRICS} | {"efficiency": efficiency, "driving_score": 80.0}
        return {"episode": {"planner": planner, "scene": "merge", "seed": 2000000},
                "latency_ms": {"tick": {"median": 30.0, "p99": 60.0}}, **values}

    results = [episode("expert", 95.0), episode("cogad-safe", float("nan"))]
    folder.mkdir(parents=True)
    Image.new("RGB", (8, 8)).save(folder / "cogad-safe_merge_2000000.gif")
    return write_json_atomic(folder / "summary.json", {"summary": summarise(results, ["expert", "cogad-safe"]),
                                                       "episodes": results})


def _assert_renders(text, folder):
    """Every table of the Markdown renders as a table, every image it names exists, and no Python
    repr or bare nan is left in it."""
    import re

    import markdown

    html = markdown.markdown(text, extensions=["tables"])
    assert html.count("<table>") == text.count("\n|---") >= 4  # both protocols, refinement, closed loop
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert images and all((folder / image).is_file() for image in images)
    assert any(image.endswith(".gif") for image in images) and html.count("<img") == len(images)
    assert not re.search(r"\bnan\b|\{'|\[\]|<[A-Za-z]+ object", text)
    assert "| n/a |" in text and "n/a: not measured" in text  # the missing efficiency, explained


def test_pull_away_is_scored_on_standing_samples_whose_expert_drives_off():
    """Three samples: standing with the expert driving 10 m off (counted), standing with the expert
    staying (not counted: it waits), moving (not counted). A planner that stays plans 0 m there."""
    from cogad.evaluation.open_loop.evaluator import format_pull_away, pull_away_scores

    steps = 6
    truth = np.zeros((3, steps, 3))
    truth[0, :, 0] = np.linspace(0.5, 10.0, steps)  # pulls away
    truth[2, :, 0] = np.linspace(5.0, 30.0, steps)  # already driving
    arrays = {"ego_future": truth, "ego_future_mask": np.ones((3, steps), bool), "speed": np.array([0.0, 0.1, 10.0])}
    goes = truth[..., :2].copy()
    goes[0, :, 0] *= 0.4  # drives off, 4 m of the expert's 10
    stays = np.zeros((3, steps, 2))
    scores = pull_away_scores([("cogad", goes), ("constant_velocity", stays)], arrays)
    assert scores["samples"] == 1 and scores["expert_m"] == 10.0
    assert scores["planners"]["cogad"]["planned_m"] == 4.0
    assert abs(scores["planners"]["cogad"]["endpoint_error_m"] - 6.0) < 1e-9
    assert scores["planners"]["constant_velocity"] == {"planned_m": 0.0, "endpoint_error_m": 10.0}
    table = format_pull_away({"pull_away": scores})
    assert "1 samples, the expert drives 10.0 m" in table[0] and "| cogad | 4.0 | 6.00 |" in table
