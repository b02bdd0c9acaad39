"""The network-to-safety conversion and one planning tick through both."""
import time

import numpy as np
import torch

from cogad.model.network import CogAD
from cogad.stack.inputs import forecast_headings, to_safety_inputs
from cogad.safety.config import REAL_TIME_BUDGET_S
from cogad.stack.planner import TICK_MARGIN_S, TICK_S, NetworkPlanner, stack_safety_layer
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


def test_forecast_headings_follow_real_motion_and_ignore_short_or_backward_steps():
    centre, yaw = np.zeros((1, 2)), np.array([0.1])
    t = np.arange(1, 7)[None, None, :, None]
    turning = np.concatenate([np.stack([5.0 * t[..., 0], 0.0 * t[..., 0]], -1)[:, :, :3],
                              np.array([[[[15.0, 5.0], [15.0, 10.0], [15.0, 15.0]]]])], 2)  # east, then north
    crawling = np.stack([0.3 * t[..., 0], 0.2 * (-1.0) ** t[..., 0]], -1)  # 0.3 m steps zig-zagging
    backing = np.stack([-2.0 * t[..., 0], 0.0 * t[..., 0]], -1)  # 2 m steps against the heading
    headings = forecast_headings(np.repeat(centre, 3, 0), np.repeat(yaw, 3), np.concatenate([turning, crawling, backing]))
    assert np.allclose(headings[0, 0, :3], 0.0) and np.allclose(headings[0, 0, 3:], np.pi / 2)
    assert np.allclose(headings[1], 0.1)  # too short to say: the box's heading is kept
    assert np.allclose(headings[2], 0.0)  # a box backing up keeps pointing along its axis


def test_the_tick_deadline_gives_the_safety_layer_what_the_network_left(monkeypatch):
    torch.manual_seed(0)
    config = tiny_config()
    raster = random_batch(config).raster[0].numpy()
    budgets = []
    for layer_budget, tick in ((REAL_TIME_BUDGET_S, TICK_S), (0.0, TICK_S), (REAL_TIME_BUDGET_S, None)):
        planner = NetworkPlanner(CogAD(config), safety=stack_safety_layer(layer_budget), sensor_occupancy=False,
                                 tick_s=tick)
        layer_plan, propose = planner.safety.plan, planner.propose

        def spy(*args, **kwargs):
            budgets.append(args[6])  # safe_handoff hands the tick's budget on as the seventh argument
            return layer_plan(*args, **kwargs)

        def slow_network(*args):
            time.sleep(0.05)
            return propose(*args)

        monkeypatch.setattr(planner.safety, "plan", spy)
        monkeypatch.setattr(planner, "propose", slow_network)
        planner.plan(raster, 2, EgoState(speed=10.0))
    # a 50 ms network leaves the layer less than its own 60 ms: at most what is left of the deadline
    assert budgets[0] is not None and budgets[0] < TICK_S - TICK_MARGIN_S - 0.05 < REAL_TIME_BUDGET_S
    assert budgets[1] is None  # a layer with no wall-clock budget (the closed loop's) gets no deadline
    assert budgets[2] is None  # nor does a one-shot plan (`cogad plan`): its layer keeps its own budget
