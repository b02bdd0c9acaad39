"""The network-to-safety conversion and one planning tick through both."""
import numpy as np
import torch

from cogad.model.network import CogAD
from cogad.stack.inputs import to_safety_inputs
from cogad.stack.planner import NetworkPlanner
from cogad.safety.handoff import PlanStatus
from cogad.safety.types import EgoState

from tests.model.batches import random_batch, tiny_config


def test_plan_output_becomes_candidates_and_agents():
    torch.manual_seed(0)
    config = tiny_config()
    model = CogAD(config).eval()
    batch = random_batch(config)
    with torch.no_grad():
        out = model(batch.raster, batch.command)
    candidates, agents = to_safety_inputs(out, index=1, detection_score=0.0)
    assert candidates.waypoints.shape == (config.intents * config.modes, config.future_steps, 2)
    assert np.isclose(candidates.probabilities.sum(), 1.0, atol=1e-5)
    k = 5 * config.modes + 2  # candidate of intent 5, mode 2
    assert candidates.intent_ids[k] == 5 and candidates.mode_ids[k] == 2
    assert np.allclose(candidates.waypoints[k], out.trajectories[1, 5, 2].numpy())
    expected = out.intent_probs[1, 5] * out.mode_probs[1, 5, 2]
    assert np.isclose(candidates.probabilities[k], expected.item(), rtol=1e-5)
    assert agents.futures.shape == (config.agent_queries, config.modes, config.future_steps, 3)
    assert np.allclose(agents.futures[..., :2], out.forecasts[1].numpy())
    _, none = to_safety_inputs(out, detection_score=1.01)
    assert none.count == 0


def test_one_tick_returns_the_raw_plan_beside_the_handoff():
    torch.manual_seed(0)
    config = tiny_config()
    planner = NetworkPlanner(CogAD(config))
    raster = random_batch(config).raster[0].numpy()
    result = planner.plan(raster, 2, EgoState(speed=10.0))
    assert result.raw.shape == (config.future_steps, 2)
    with torch.no_grad():
        out = planner.model(torch.as_tensor(raster)[None], torch.tensor([2]))
    _, _, expected = out.select("deterministic")
    assert np.allclose(result.raw, expected[0].numpy(), atol=1e-5)
    assert result.handoff.is_finite() and result.handoff.duration >= 5.0 - 1e-9
    assert result.handoff.status in tuple(PlanStatus) and result.handoff.timings_s["network"] > 0
