"""The open-loop evaluator end to end on a tiny dataset (raw, refined and baseline), and the report."""
import json

from cogad.model.checkpoint import save_checkpoint
from cogad.cli import EXIT_OK, main
from cogad.evaluation.open_loop.evaluator import evaluate, format_table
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

    ckpt = tmp_path / "ckpt"
    save_checkpoint(ckpt, model)
    assert main(["eval", "open-loop", "--checkpoint", str(ckpt), "--data", str(tiny_dataset), "--max-samples", "4",
                 "--out", str(tmp_path / "ol.json"), "--quiet"]) == EXIT_OK
    assert main(["plan", "--checkpoint", str(ckpt), "--data", str(tiny_dataset), "--index", "2",
                 "--out", str(tmp_path / "plan.json"), "--figure", str(tmp_path / "plan.png")]) == EXIT_OK
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert len(plan["raw"]["xy"]) == 6 and plan["handoff"]["t"][-1] >= 5.0
    assert main(["report", "--open-loop", str(tmp_path / "ol.json"), "--plan", str(tmp_path / "plan.json"),
                 "--out", str(tmp_path / "report")]) == EXIT_OK
    text = (tmp_path / "report" / "report.md").read_text()
    assert "## Open loop" in text and "figures/plan_1.png" in text and "figures/profiles_1.png" in text
    assert (tmp_path / "report" / "figures" / "profiles_1.png").stat().st_size > 10_000
    assert main(["report", "--out", str(tmp_path / "r2")]) == 2
    capsys.readouterr()
