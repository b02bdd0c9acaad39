"""Turn a recorded episode into 2 Hz keyframe samples in each keyframe's ego frame."""
from __future__ import annotations

import numpy as np

from cogad.dataset.sample import DrivingSample, PoseColumn, SampleLayout
from cogad.perception.columns import AgentColumn
from cogad.safety.geometry import wrap_angle
from cogad.sim.frames import world_to_ego
from cogad.sim.raster import SAMPLE_MARGIN_M, BevRenderer, BevSpec, SensorFrame
from cogad.sim.recorder import EpisodeLog, StateColumn
from cogad.sim.road_map import clip_polyline_runs, resample_polyline
from cogad.sim.scenes import FIRST_KEYFRAME_S, SCENES, SIM_DT_S

KEYFRAME_PERIOD_S = 0.5
# Agents this close at t0 are recorded, in the BEV or not: the ego covers at most ~100 m in 3 s and
# an agent as much again, so nothing farther can touch the ego's future.
NEARBY_RADIUS_M = 200.0
# the sensor's agent boxes (BoxColumn: x, y, yaw, length, width) out of the recorded states
BOX_FROM_STATE = [StateColumn.X, StateColumn.Y, StateColumn.YAW, StateColumn.LENGTH, StateColumn.WIDTH]


def _steps(seconds: float) -> int:
    return int(round(seconds / SIM_DT_S))


def keyframe_steps(log: EpisodeLog, layout: SampleLayout, spec: BevSpec, after_first_stop: bool = False) -> list[int]:
    """Simulation steps of the keyframes that have their whole history and future in the log, and
    whose future the expert drove unperturbed (a perturbed past is what recovery data is for).
    after_first_stop keeps only those from the log's first forced stop on (StopNoise): before it, the
    run is the same as the one without stops."""
    first = max(_steps(FIRST_KEYFRAME_S), _steps(spec.history_s[0]))
    if after_first_stop:
        if log.stopped is None or not log.stopped.any():
            return []
        stop, period = int(np.argmax(log.stopped)), _steps(KEYFRAME_PERIOD_S)
        first += max(0, -(-(stop - first) // period)) * period  # on the keyframes' grid
    horizon = layout.future_steps * _steps(layout.future_dt_s)
    last = log.num_steps - 1 - horizon
    steps = range(first, last + 1, _steps(KEYFRAME_PERIOD_S))
    if log.perturbed is None or not log.perturbed.any():
        return list(steps)
    return [s for s in steps if not log.perturbed[s + 1:s + horizon + 1].any()]


def sensor_frame(log: EpisodeLog, step: int) -> SensorFrame:
    """What the ego's sensor sees at one step of the log: every other present road user's box."""
    others = np.flatnonzero(log.present[step])
    others = others[others != 0]
    st = log.states[step]
    return SensorFrame(ego_xy=st[0, :2], ego_yaw=float(st[0, 2]), agent_boxes=st[others][:, BOX_FROM_STATE])


def _in_range(xy: np.ndarray, spec: BevSpec) -> np.ndarray:
    return (xy[..., 0] >= spec.x_range[0]) & (xy[..., 0] <= spec.x_range[1]) & (xy[..., 1] >= spec.y_range[0]) & (xy[..., 1] <= spec.y_range[1])


def map_elements(renderer: BevRenderer, ego_xy: np.ndarray, ego_yaw: float, layout: SampleLayout):
    """Map polylines inside the BEV range, resampled to fixed length. Returns (points, classes, mask)."""
    spec = renderer.spec
    points = np.zeros((layout.max_map_elements, layout.points_per_element, 2), np.float32)
    classes = np.zeros(layout.max_map_elements, np.int8)
    mask = np.zeros(layout.max_map_elements, bool)
    found: list[tuple[float, int, np.ndarray]] = []
    for line, cls in zip(renderer.road_map.lines, renderer.road_map.line_classes):
        near = np.linalg.norm(line - ego_xy, axis=1) < spec.radius + SAMPLE_MARGIN_M
        if not near.any():
            continue
        local = world_to_ego(line[near], ego_xy, ego_yaw)
        for run in clip_polyline_runs(local, _in_range(local, spec)):
            found.append((float(np.linalg.norm(run, axis=1).min()), int(cls), run))
    found.sort(key=lambda item: item[0])  # nearest first, so truncation drops the far ones
    for i, (_, cls, run) in enumerate(found[: layout.max_map_elements]):
        points[i] = resample_polyline(run, layout.points_per_element)
        classes[i] = cls
        mask[i] = True
    return points, classes, mask


def make_sample(log: EpisodeLog, step: int, renderer: BevRenderer, layout: SampleLayout) -> DrivingSample:
    if log.commands is None or log.route_points is None:
        raise ValueError(f"episode {log.scene}/{log.seed} has no route commands or route points: record it "
                         "with cogad.sim.recorder.record_episode, or give EpisodeLog.commands and .route_points")
    spec = renderer.spec
    st = log.states
    ego_xy, ego_yaw = st[step, 0, :2], float(st[step, 0, StateColumn.YAW])
    raster = renderer.render([sensor_frame(log, step - _steps(h)) for h in spec.history_s])

    stride = _steps(layout.future_dt_s)
    future_steps = step + stride * np.arange(1, layout.future_steps + 1)
    ego_future = np.zeros((layout.future_steps, 3), np.float32)
    ego_future[:, :2] = world_to_ego(st[future_steps, 0, :2], ego_xy, ego_yaw)
    ego_future[:, PoseColumn.YAW] = wrap_angle(st[future_steps, 0, StateColumn.YAW] - ego_yaw)
    ego_future_mask = log.present[future_steps, 0].copy()

    speed = st[:, 0, StateColumn.SPEED]
    # backward differences over the last 0.1 s step, as the closed-loop simulator measures them: the
    # ego motion may be a network input (the CAN-bus option), so it must not peek at the future
    acceleration = (speed[step] - speed[step - 1]) / SIM_DT_S
    yaw_rate = float(wrap_angle(st[step, 0, StateColumn.YAW] - st[step - 1, 0, StateColumn.YAW])) / SIM_DT_S

    candidates = np.flatnonzero(log.present[step])
    candidates = candidates[candidates != 0]
    local = world_to_ego(st[step, candidates, :2], ego_xy, ego_yaw)
    keep = np.linalg.norm(local, axis=1) <= NEARBY_RADIUS_M
    candidates, local = candidates[keep], local[keep]
    # the agents in the BEV first (perception's targets), then the others, each nearest first
    order = np.lexsort((np.linalg.norm(local, axis=1), ~_in_range(local, spec)))[: layout.max_agents]
    candidates, local = candidates[order], local[order]
    n = len(candidates)
    agents = np.zeros((layout.max_agents, len(AgentColumn)), np.float32)
    agents_mask = np.zeros(layout.max_agents, bool)
    agents_nearby_mask = np.zeros(layout.max_agents, bool)
    agent_future = np.zeros((layout.max_agents, layout.future_steps, 3), np.float32)
    agent_future_mask = np.zeros((layout.max_agents, layout.future_steps), bool)
    if n:
        agents[:n, :2] = local
        agents[:n, AgentColumn.YAW] = wrap_angle(st[step, candidates, StateColumn.YAW] - ego_yaw)
        agents[:n, AgentColumn.LENGTH] = st[step, candidates, StateColumn.LENGTH]
        agents[:n, AgentColumn.WIDTH] = st[step, candidates, StateColumn.WIDTH]
        agents[:n, AgentColumn.SPEED] = st[step, candidates, StateColumn.SPEED]
        agents[:n, AgentColumn.CLASS] = log.classes[candidates]
        agents_mask[:n] = _in_range(local, spec)
        agents_nearby_mask[:n] = True
        fut = st[future_steps][:, candidates]  # (T, n, 6)
        agent_future[:n, :, :2] = world_to_ego(fut[..., :2], ego_xy, ego_yaw).transpose(1, 0, 2)
        agent_future[:n, :, PoseColumn.YAW] = wrap_angle(fut[..., StateColumn.YAW] - ego_yaw).T
        agent_future_mask[:n] = log.present[future_steps][:, candidates].T
        agent_future[:n][~agent_future_mask[:n]] = 0.0

    map_points, map_classes, map_mask = map_elements(renderer, ego_xy, ego_yaw, layout)
    sample = DrivingSample(
        raster=raster,
        # the route's command, as the closed loop gives it (cogad.sim.commands), not one read off the future
        command=np.asarray(log.commands[step], np.int8),
        route_points=world_to_ego(log.route_points[step], ego_xy, ego_yaw).astype(np.float32),
        ego_future=ego_future,
        ego_future_mask=ego_future_mask,
        ego_state=np.array([speed[step], acceleration, yaw_rate], np.float32),
        agents=agents,
        agents_mask=agents_mask,
        agents_nearby_mask=agents_nearby_mask,
        agent_future=agent_future,
        agent_future_mask=agent_future_mask,
        map_points=map_points,
        map_classes=map_classes,
        map_mask=map_mask,
        scene=np.asarray(list(SCENES).index(log.scene), np.int8),
        seed=np.asarray(log.seed, np.int64),
        time_s=np.asarray(step * SIM_DT_S, np.float32),
    )
    sample.validate()
    return sample


def episode_samples(log: EpisodeLog, spec: BevSpec, layout: SampleLayout,
                    after_first_stop: bool = False) -> list[DrivingSample]:
    """All keyframe samples of an accepted episode (empty for a rejected one); after_first_stop as
    keyframe_steps."""
    if log.outcome != "ok":
        return []
    steps = keyframe_steps(log, layout, spec, after_first_stop)
    if not steps:
        return []
    renderer = BevRenderer(spec, log.road_map)
    return [make_sample(log, step, renderer, layout) for step in steps]
