"""Agents straight from the sensor's BEV occupancy, for the safety layer to screen beside the
network's predictions: a check that does not depend on the learned detector (the safety-cage habit
of screening raw sensor occupancy, as Autoware's obstacle stop does with its point cloud).

Each connected blob of the newest agent channel becomes a box (its principal axes and extent). Its
velocity is a least-squares line through its centroids in every history frame (each frame's blob
nearest to the one matched in the next newer frame): the frames are drawn in the ego frame of their
own time, so each frame's centroids are first seen from the ego's pose now, by the ego's odometry
at that frame (or the arc of its speed and yaw rate), and the ego's forward travel is added back.
The future is constant velocity in three modes, the fitted speed and that speed plus and minus the
quantisation error of the fit (pixels of 0.6 m over 0.3 s: ~1.5 m/s), so that screening covers what
the raster cannot resolve; a blob that does not move spreads them along its long axis, or along the
ego's travel when it is about as long as wide. Given the map's lanes, a moving blob on a lane is
driven along it, and along each lane it may take on (cogad.stack.lane_following). Blobs of two
touching cars merge into one larger box, which errs on the safe side.

The network's detections are checked against the blobs (`supported`), moved onto the blob of their
car (`anchored`), and their forecasts retimed to start from the speed the blob measures and to
brake and accelerate no harder than a road vehicle can (`drivable_forecasts`).
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from cogad.sim.raster import BevSpec
from cogad.safety.geometry import along_paths, wrap_angle
from cogad.safety.types import BoxColumn, PredictedAgents
from cogad.stack.lane_following import LaneGraph, along_path

MAX_STEP_MATCH_M = 3.5  # a blob moves less than this relative to the ego between consecutive frames (0.1 s)
SPEED_UNCERTAINTY = 1.5  # [m/s] the spread of the slower and faster modes
OCCUPANCY_CLASS = 2  # the class label the occupancy agents carry (the detector's are 0 and 1)
MIN_PIXELS = 3  # smaller blobs are the raster's edge cutting a car, or noise
SUPPORT_MARGIN_M = 1.0  # a detection's box grown by this must hold an occupied pixel to count as seen
ANCHOR_RADIUS_M = 3.0  # a detection and a blob whose centres are this close, each the other's nearest, are one car
SQUARE_RATIO = 1.5  # a blob whose sides differ by less than this factor has no long axis
ANCHOR_MAX_EXTRA_LENGTH_M = 2.0  # a blob longer than its detection by more than this is two cars merged
# what a road vehicle can do from the speed the sensor measures: about 0.9 g of braking, and the
# acceleration of a quick car
AGENT_MAX_BRAKE = 9.0  # [m/s^2]
AGENT_MAX_ACCEL = 5.0  # [m/s^2]
# a blob measured at least this fast moves for certain (twice the fit's quantisation error): its
# direction of travel overrules a forecast mode that heads the other way
MEASURED_MOTION_MPS = 2 * SPEED_UNCERTAINTY
# the lanes a blob on the map's lanes may take, at most (a junction's straight, left and right)
LANE_PATHS = 3
DISTINCT_PATH_M = 1.0  # two lane forecasts ending closer than this are one


EIGHT_CONNECTED = np.ones((3, 3), bool)  # pixels that touch at a corner are one blob


def _blobs(channel: np.ndarray, centres: np.ndarray) -> list[tuple[np.ndarray, tuple[bool, bool]]]:
    """(pixel centres, (whether the blob touches the raster's front or back edge, whether it touches
    its left or right edge)) of every connected blob, its pixels in the raster's row-major order:
    rows run along x, columns along y (BevSpec). The labelled pixels are grouped by label once (a
    mask of the whole raster per blob cost most of a tick's sensor reading)."""
    labels, count = ndimage.label(channel, structure=EIGHT_CONNECTED)
    if count == 0:
        return []
    flat = labels.ravel()
    pixels = np.flatnonzero(flat)
    pixels = pixels[np.argsort(flat[pixels], kind="stable")]  # by label, each label's in raster order
    bounds = np.searchsorted(flat[pixels], np.arange(1, count + 2)).tolist()  # label k: bounds[k-1]:bounds[k]
    height, width = channel.shape
    rows, cols = np.divmod(pixels, width)
    on_x_edge = (rows == 0) | (rows == height - 1)
    on_y_edge = (cols == 0) | (cols == width - 1)
    flat_centres = centres.reshape(-1, 2)
    return [(flat_centres[pixels[start:stop]], (bool(on_x_edge[start:stop].any()), bool(on_y_edge[start:stop].any())))
            for start, stop in zip(bounds[:-1], bounds[1:]) if stop - start >= MIN_PIXELS]


def _blob_pose(pts: np.ndarray, spec: BevSpec) -> tuple[np.ndarray, float, float, float]:
    """(centre (2,), yaw of the long axis [rad], length, width [m]) of a blob's pixel centres."""
    centre = pts.mean(0)
    # principal axes of the pixel centres, and their spread along each plus a pixel's footprint.
    # The renderer outlines every box (each pixel its edge passes through is marked), so the spread
    # alone is already 0.2-0.35 m over the car's size and the footprint makes it 0.7-1.2 m over
    # (600 rendered cars read back): kept as a margin, since with the spread alone cogad-safe
    # collided in 6 of 75 held-out episodes against 4 (docs/benchmarks.md)
    rx, ry = spec.resolution
    cov = np.cov((pts - centre).T)
    axis = np.linalg.eigh(cov)[1][:, -1]
    yaw = float(np.arctan2(axis[1], axis[0]))
    rot = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    local = (pts - centre) @ rot.T
    length = float(np.ptp(local[:, 0]) + rx * abs(np.cos(yaw)) + ry * abs(np.sin(yaw)))  # pixels: rx x ry
    width = float(np.ptp(local[:, 1]) + rx * abs(np.sin(yaw)) + ry * abs(np.cos(yaw)))
    return centre, yaw, length, width


def ego_arc_history(history_s, ego_speed: float, ego_yaw_rate: float) -> np.ndarray:
    """(H, 3) [x, y, yaw] of the ego at each history time (history_s [s] before now, oldest first),
    in the ego frame of now, had it driven at ego_speed [m/s] on an arc at ego_yaw_rate [rad/s]: the
    ego's past where no odometry gives it."""
    tau = -np.asarray(history_s, float)
    turn = ego_yaw_rate * tau
    if ego_yaw_rate == 0.0:
        return np.c_[ego_speed * tau, np.zeros_like(tau), np.zeros_like(tau)]
    return np.c_[ego_speed * np.sin(turn) / ego_yaw_rate, ego_speed * (1.0 - np.cos(turn)) / ego_yaw_rate, turn]


def _seen_from_now(points: np.ndarray, then: np.ndarray, tau: float, ego_speed: float) -> np.ndarray:
    """Points (N, 2) of the frame drawn at time tau (< 0) [s], when the ego stood at `then` (3,)
    [x, y, yaw] in the ego frame of now: in that frame, less the straight travel at ego_speed (the
    forward travel is added back to the fitted velocity). Seen only as drawn, with the forward
    travel added back, a standing car 20 m to the side of an ego turning at 0.4 rad/s (a
    roundabout) moved at 8 m/s."""
    c, s = np.cos(then[2]), np.sin(then[2])
    return points @ np.array([[c, s], [-s, c]]) + then[:2] - np.array([ego_speed * tau, 0.0])


def blob_motions(raster: np.ndarray, spec: BevSpec, ego_speed: float, ego_history: np.ndarray | None = None) -> list[dict]:
    """Every blob of the newest agent channel: its box (centre, yaw, length, width), whether it is
    elongated, and its velocity (2,) [m/s] over the ground, ego frame. ego_history (H, 3): the ego's
    pose [x, y, yaw] at each history frame's time in the ego frame of now (odometry, or
    ego_arc_history); None: the ego drove straight on at ego_speed."""
    raster = np.asarray(raster)
    if raster.shape != (spec.num_channels, spec.height, spec.width):
        raise ValueError(f"occupancy_agents: raster of shape {raster.shape} does not match the BEV spec "
                         f"{(spec.num_channels, spec.height, spec.width)}")
    names = spec.channel_names
    channels = [names.index(f"agents_t-{h:.1f}") for h in spec.history_s]  # oldest first
    times = -np.asarray(spec.history_s, float)
    centres = spec.pixel_centres()
    now = _blobs(raster[channels[-1]] > 0.5, centres)
    if ego_history is not None:
        ego_history = np.asarray(ego_history, float)
        if ego_history.shape != (len(times), 3) or not np.isfinite(ego_history).all():
            raise ValueError(f"occupancy_agents: ego_history must be finite poses ({len(times)}, 3), one per "
                             f"history frame, got shape {ego_history.shape}")

    def seen(points: np.ndarray, k: int) -> np.ndarray:
        return points if ego_history is None else _seen_from_now(points, ego_history[k], times[k], ego_speed)

    # each history frame's blob centroids (B, 2), seen from now, and whether each is cut by the edge
    history = []
    for k, c in enumerate(channels[:-1]):
        blobs = _blobs(raster[c] > 0.5, centres)
        centroids = np.array([b.mean(0) for b, _ in blobs]).reshape(-1, 2)
        history.append((seen(centroids, k), [any(edges) for _, edges in blobs]))
    out = []
    for pts, edges_now in now:
        centre, yaw, length, width = _blob_pose(pts, spec)
        # the blob's centroids back in time; a blob cut by the raster's edge has a biased centroid,
        # so it links the chain but enters the fit only where fewer than two centroids are whole
        # (a car driving into the raster from its edge is cut in every frame)
        linked_t, linked_xy, whole, last = [times[-1]], [centre], [not any(edges_now)], centre
        for k in range(len(history) - 1, -1, -1):  # newest history frame first
            centroids, cut = history[k]
            if not len(centroids):
                break
            offset = centroids - last
            gaps = np.sqrt(offset[:, 0] ** 2 + offset[:, 1] ** 2)
            j = int(np.argmin(gaps))
            if gaps[j] > MAX_STEP_MATCH_M:
                break
            last = centroids[j]
            linked_t.append(times[k])
            linked_xy.append(last)
            whole.append(not cut[j])
        if sum(whole) >= 2:
            fit = np.array(whole)
            velocity = _fitted_velocity(np.array(linked_t)[fit], np.array(linked_xy)[fit])
        elif len(linked_t) >= 2:
            # only cut centroids: the part of a car in view grows from (or shrinks to) the edge, and
            # its centroid moves across that edge at half the car's speed
            velocity = _fitted_velocity(np.array(linked_t), np.array(linked_xy)) * _edge_gain(edges_now)
        else:
            velocity = np.zeros(2)
        velocity = velocity + np.array([ego_speed, 0.0])
        elongated = length > SQUARE_RATIO * width or width > SQUARE_RATIO * length
        out.append(dict(centre=centre, yaw=yaw, length=length, width=width, velocity=velocity, elongated=elongated))
    return out


def _edge_gain(edges: tuple[bool, bool]) -> np.ndarray:
    """(2,) what a cut blob's centroid velocity is multiplied by to be its car's: 2 across each
    raster edge that the blob touches (edges: as _blobs reports them, front or back, left or right),
    1 along it."""
    return np.where(edges, 2.0, 1.0)


def _fitted_velocity(t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(2,) the slope of the least-squares line through positions xy (K, 2) at times t (K,), K >= 2 (np.polyfit's
    degree-1 fit, in closed form)."""
    dt = t - t.mean()
    return dt @ (xy - xy.mean(0)) / (dt @ dt)


def occupancy_agents(raster: np.ndarray, spec: BevSpec, ego_speed: float, steps: int = 6, dt: float = 0.5,
                     lanes: LaneGraph | None = None, ego_history: np.ndarray | None = None) -> PredictedAgents:
    """PredictedAgents (confidence 1) from a raster (C, H, W): three constant-velocity modes, the
    measured speed and that speed plus and minus SPEED_UNCERTAINTY. With the map's lanes, a moving
    blob on a lane is driven along it instead (cogad.stack.lane_following), at the same three
    speeds, and along each further lane it may take at the measured speed: 2 + LANE_PATHS modes,
    those a blob does not take carried with probability 0. ego_history: see blob_motions."""
    boxes, futures, probabilities = [], [], []
    t = np.arange(1, steps + 1) * dt
    modes_count = 3 if lanes is None else 2 + LANE_PATHS
    for blob in blob_motions(raster, spec, ego_speed, ego_history):
        centre, yaw, length, width = blob["centre"], blob["yaw"], blob["length"], blob["width"]
        velocity = blob["velocity"]
        speed = float(np.linalg.norm(velocity))
        # a blob that does not move spreads its speed along its long axis, when it has one; a blob
        # about as long as wide (a post, a barrier) has no axis to trust, and its spread lies along
        # the ego's travel, the direction of the largest error of the fit (the ego's own motion added
        # back): an axis read off a square blob can point anywhere, across the ego's lane included
        resting = np.array([np.cos(yaw), np.sin(yaw)]) if blob["elongated"] else np.array([1.0, 0.0])
        if speed < MEASURED_MOTION_MPS:
            # below twice the fit's quantisation error the measured direction is noise: only the part
            # along that axis is kept, where a car creeps (it cannot slide sideways) and where the fit
            # errs most. Kept whole, the fit gave the standing barrier at a merge lane's end 1.5 m/s
            # towards the ego's lane (one pixel's shift over the history), forecast 4.5 m into it
            # within 3 s, and up to 158 of the layer's 186 candidates ran into it
            along = float(velocity @ resting)
            velocity, speed = along * resting, abs(along)
        direction = velocity / speed if speed > 1.0 else resting
        paths = []
        if speed > 1.0:  # a moving blob points where it goes
            heading = float(np.arctan2(direction[1], direction[0]))
            if abs(wrap_angle(heading - yaw)) > np.pi / 2:
                yaw = float(wrap_angle(yaw + np.pi))
            if lanes is not None and lanes.count:
                paths = lanes.paths(centre, heading, (speed + SPEED_UNCERTAINTY) * t[-1] + 1.0, LANE_PATHS)
        spreads = (0.0, -SPEED_UNCERTAINTY, SPEED_UNCERTAINTY)
        if paths:
            distances = np.maximum(speed + np.array(spreads), 0.0)[:, None] * t  # (3, T)
            modes = list(along_path(paths[0], centre, distances, t))
        else:
            modes = []
            for spread in spreads:
                v = velocity + spread * direction if speed + spread > 0 else np.zeros(2)
                modes.append(np.c_[centre[None] + t[:, None] * v, np.full(steps, yaw)])
        for path in paths[1:]:
            mode = along_path(path, centre, speed * t, t)
            # two matched lanes that lead the same way (a lane and the turn it runs into) are one mode
            if min(np.linalg.norm(m[-1, :2] - mode[-1, :2]) for m in modes) > DISTINCT_PATH_M:
                modes.append(mode)
        probability = np.r_[np.full(len(modes), 1.0 / len(modes)), np.zeros(modes_count - len(modes))]
        modes += [modes[0]] * (modes_count - len(modes))
        boxes.append([centre[0], centre[1], yaw, max(length, width), min(length, width)])
        futures.append(np.stack(modes))
        probabilities.append(probability)
    if not boxes:
        return PredictedAgents.empty(modes_count, steps, dt)
    a = len(boxes)
    return PredictedAgents(np.array(boxes, float), np.ones(a), np.full(a, OCCUPANCY_CLASS, int), np.array(futures, float),
                           np.array(probabilities, float), dt)


def supported(agents: PredictedAgents, raster: np.ndarray, spec: BevSpec, margin_m: float = SUPPORT_MARGIN_M) -> np.ndarray:
    """(A,) bool: agents whose box (grown by margin_m) holds at least one occupied pixel of the newest
    agent channel, or that lie where the raster cannot tell (outside it or within margin_m of its
    edge). A detection with no support in the sensor's own occupancy is a hallucination of the
    network: kept, it would block the ego's path with a car that is not there."""
    if agents.count == 0:
        return np.zeros(0, bool)
    channel = np.asarray(raster)[spec.channel_names.index(f"agents_t-{spec.history_s[-1]:.1f}")] > 0.5
    pts = spec.pixel_centres()[channel]  # (P, 2)
    x, y = agents.boxes[:, BoxColumn.X], agents.boxes[:, BoxColumn.Y]
    unseen = ((x < spec.x_range[0] + margin_m) | (x > spec.x_range[1] - margin_m)
              | (y < spec.y_range[0] + margin_m) | (y > spec.y_range[1] - margin_m))
    if len(pts) == 0:
        return unseen
    c, s = np.cos(agents.boxes[:, BoxColumn.YAW]), np.sin(agents.boxes[:, BoxColumn.YAW])
    d = pts[None] - agents.boxes[:, None, :2]  # (A, P, 2)
    along = np.abs(d[..., 0] * c[:, None] + d[..., 1] * s[:, None])
    across = np.abs(-d[..., 0] * s[:, None] + d[..., 1] * c[:, None])
    half_length, half_width = agents.boxes[:, BoxColumn.LENGTH, None] / 2, agents.boxes[:, BoxColumn.WIDTH, None] / 2
    inside = (along <= half_length + margin_m) & (across <= half_width + margin_m)
    return unseen | inside.any(1)


def _whole_inside(boxes: np.ndarray, spec: BevSpec) -> np.ndarray:
    """(B,) bool: boxes (B, 5) whose circumscribed circle lies inside the raster."""
    half_diagonal = 0.5 * np.hypot(boxes[:, BoxColumn.LENGTH], boxes[:, BoxColumn.WIDTH])
    x, y = boxes[:, BoxColumn.X], boxes[:, BoxColumn.Y]
    return ((x - half_diagonal > spec.x_range[0]) & (x + half_diagonal < spec.x_range[1])
            & (y - half_diagonal > spec.y_range[0]) & (y + half_diagonal < spec.y_range[1]))


def _blob_matches(det: np.ndarray, occ: np.ndarray, spec: BevSpec, radius_m: float):
    """Detection boxes (D, 5) against blob boxes (O, 5), both non-empty: (match (D,) bool, the nearest
    blob of each detection (D,), whether that blob lies whole inside the raster (D,), whether it is
    one car's (D,)). A detection and a blob match when their centres lie within radius_m, each the
    other's nearest, and the blob is one car's, whole inside the raster."""
    gaps = np.linalg.norm(det[:, None, :2] - occ[None, :, :2], axis=-1)  # (D, O)
    nearest_occ, nearest_det = gaps.argmin(1), gaps.argmin(0)
    i, j = np.arange(len(det)), nearest_occ
    inside = _whole_inside(occ[j], spec)
    one_car = occ[j, BoxColumn.LENGTH] <= det[:, BoxColumn.LENGTH] + ANCHOR_MAX_EXTRA_LENGTH_M
    return (gaps[i, j] <= radius_m) & (nearest_det[j] == i) & inside & one_car, j, inside, one_car


def unseen_detections(detections: PredictedAgents, occupancy: PredictedAgents, spec: BevSpec,
                      radius_m: float = ANCHOR_RADIUS_M) -> PredictedAgents:
    """The detections that are not a blob's car (the pairs `anchored` takes left out): the cars the
    sensor does not see whole and alone, beyond the raster, at its edge, or in the blob of two cars."""
    if detections.count == 0 or occupancy.count == 0:
        return detections
    match = _blob_matches(detections.boxes, occupancy.boxes, spec, radius_m)[0]
    return detections.take(np.flatnonzero(~match))


def anchored(detections: PredictedAgents, occupancy: PredictedAgents, spec: BevSpec,
             radius_m: float = ANCHOR_RADIUS_M, drop_unmatched: bool = False) -> PredictedAgents:
    """The detections moved onto the sensor's own measurement of them. A detection and an occupancy
    box whose centres lie within radius_m, each the other's nearest, are one car; where that box is
    one car's blob (no longer than the detection by more than ANCHOR_MAX_EXTRA_LENGTH_M) and lies
    whole inside the raster (a blob cut by the edge has a biased centre), the detection's box and
    every one of its forecasts are translated by the offset between the two centres. The network's
    heading, size and forecast paths are kept: only its regression's position error goes, which the
    raster resolves to about a pixel (0.8 x 0.5 m) and the learned detector does not (measured at a
    junction: a car in the opposing lane detected 1.3 m into the ego's lane, and forecast there).
    Each forecast is then driven along its path from the speed the blob measures, as a road vehicle
    can (drivable_forecasts). Where the blob clearly moves (MEASURED_MOTION_MPS), a mode that starts
    off against its direction of travel is the blob's own constant-velocity forecast instead: the
    learned detector reads some cars back to front (measured at a junction: the car ahead, driving
    away at 7 m/s, detected heading at the ego, with two modes that drove into it while it waited
    to turn). Detections without such a blob are left as they are, unless drop_unmatched: then a
    detection whose box lies whole inside the raster, and whose nearest blob is one car's and whole
    inside it too, is dropped when it is not that blob's match. The raster shows every car within
    it, each as its own blob, and that blob is screened as it is; such a detection is a second
    detection of a car or one metres off its car (measured at a junction: a car detected heading at
    the ego between two crossing cars, 4 m from either, and forecast through the waiting ego)."""
    if detections.count == 0 or occupancy.count == 0:
        return detections
    det, occ = detections.boxes, occupancy.boxes
    match, j, inside, one_car = _blob_matches(det, occ, spec, radius_m)
    if drop_unmatched:
        keep = match | ~(_whole_inside(det, spec) & inside & one_car)
        if not keep.all():
            kept = np.flatnonzero(keep)
            return anchored(detections.take(kept), occupancy, spec, radius_m) if len(kept) else detections.take(kept)
    if not match.any():
        return detections
    shift = np.where(match[:, None], occ[j, :2] - det[:, :2], 0.0)  # (D, 2)
    boxes = det.copy()
    boxes[:, :2] += shift
    futures = np.array(detections.futures, float, copy=True)
    futures[..., :2] += shift[:, None, None, :]
    dt = detections.dt
    for d in np.flatnonzero(match):
        # the blob's measured speed (its middle mode), which the detection's forecasts must start from
        blob_path = occupancy.futures[j[d], 0]  # (T, 3): constant velocity from the blob's centre
        velocity = (blob_path[0, :2] - occ[j[d], :2]) / occupancy.dt
        measured = float(np.linalg.norm(velocity))
        futures[d] = drivable_forecasts(boxes[d, :2], futures[d], measured, dt)
        if measured >= MEASURED_MOTION_MPS and occupancy.dt == dt and blob_path.shape[0] == futures.shape[2]:
            against = (futures[d, :, 0, :2] - boxes[d, :2]) @ velocity < 0
            futures[d, against] = blob_path
    return PredictedAgents(boxes, detections.confidence, detections.classes, futures, detections.mode_probs,
                           detections.dt)


def drivable_forecasts(now: np.ndarray, futures: np.ndarray, speed: float, dt: float,
                       max_brake: float = AGENT_MAX_BRAKE, max_accel: float = AGENT_MAX_ACCEL) -> np.ndarray:
    """Forecast modes (K, T, 3) [x, y, yaw] of an agent at `now` (2,) retimed along their own paths so
    that the agent's speed starts from the measured `speed` [m/s] and changes by no more than a road
    vehicle can (max_brake, max_accel [m/s^2]) each step of dt; past a path's end it runs on straight
    along the mode's last heading. A mode that is drivable is returned as it is.

    The learned forecaster gives a car measured at 26 m/s a mode that stands still within the second
    (a deceleration of 26 m/s^2), with a probability of 0.2, at the raster's far edge; screened as
    forecast, it is a parked car in the ego's lane 90 m ahead. Driven as the car can, it is a hard
    stop 37 m further on."""
    out = np.array(futures, float, copy=True)
    k, steps = out.shape[:2]
    path = np.concatenate([np.broadcast_to(np.asarray(now, float)[None, None], (k, 1, 2)), out[..., :2]], axis=1)
    step = np.linalg.norm(np.diff(path, axis=1), axis=-1)  # (K, T)
    arc = np.concatenate([np.zeros((k, 1)), np.cumsum(step, axis=1)], axis=1)
    mean = np.empty_like(step)
    previous = np.full(k, float(speed))
    for t in range(steps):
        mean[:, t] = np.clip(step[:, t] / dt, previous - max_brake * dt, previous + max_accel * dt)
        mean[:, t] = np.maximum(mean[:, t], 0.0)
        previous = mean[:, t]
    # a mode whose speeds the limits leave alone (to the centimetre per step) is drivable as forecast
    retime = np.flatnonzero((np.abs(mean - step / dt) * dt > 0.01).any(axis=1))
    if len(retime):
        # the box's heading now is the first step's, as the forecast gives none for the present
        yaw = np.unwrap(np.concatenate([out[retime, :1, 2], out[retime, :, 2]], axis=1), axis=1)
        xy, heading, _, _ = along_paths(np.cumsum(mean[retime] * dt, axis=1), arc[retime], path[retime], yaw)
        out[retime, :, :2], out[retime, :, 2] = xy, heading
    return out


def forecast_steps(horizon_s: float, dt: float) -> int:
    """The forecast steps of dt that reach horizon_s (0 for no horizon)."""
    return int(np.ceil(horizon_s / dt - 1e-9)) if horizon_s > 0 else 0


def lengthened(agents: PredictedAgents, steps: int) -> PredictedAgents:
    """The agents with their forecasts run on to `steps` steps (when shorter) as the safety layer's
    screening runs them on past a forecast's end: at the velocity of the last step, along the last
    heading. Their steps are then those of the sensor's agents forecast to the same horizon, which
    follow their lanes all the way (a car forecast through a turn for 3 s and run on straight along
    the chord of its last step cuts the corner: measured at a junction, a car turning left into the
    opposing lane was run on straight across the ego's lane and into the waiting ego at 4.2 s, which
    kept it waiting)."""
    have = agents.futures.shape[2]
    if steps <= have:
        return agents
    if agents.count == 0:
        return PredictedAgents.empty(agents.futures.shape[1], steps, agents.dt)
    futures = np.asarray(agents.futures, float)
    last = futures[:, :, -1]
    before = futures[:, :, -2] if have > 1 else np.broadcast_to(agents.boxes[:, None, :3], last.shape)
    k = np.arange(1, steps - have + 1)[None, None, :, None]
    run_on = np.concatenate([last[:, :, None, :2] + k * (last - before)[:, :, None, :2],
                             np.broadcast_to(last[:, :, None, 2:], (*last.shape[:2], len(k[0, 0]), 1))], axis=-1)
    return PredictedAgents(agents.boxes, agents.confidence, agents.classes, np.concatenate([futures, run_on], axis=2),
                           agents.mode_probs, agents.dt)


def merged(first: PredictedAgents, second: PredictedAgents) -> PredictedAgents:
    """Both sets of agents in one container; modes are padded with zero-probability copies of the
    first mode so that the counts agree."""
    if second.count == 0:
        return first
    if first.count == 0:
        return second
    modes = max(first.futures.shape[1], second.futures.shape[1])

    def pad(p: PredictedAgents) -> tuple[np.ndarray, np.ndarray]:
        extra = modes - p.futures.shape[1]
        fut = np.concatenate([p.futures, np.repeat(p.futures[:, :1], extra, 1)], 1) if extra else p.futures
        prob = np.concatenate([p.mode_probs, np.zeros((p.count, extra))], 1) if extra else p.mode_probs
        return fut, prob

    if first.dt != second.dt or first.futures.shape[2] != second.futures.shape[2]:
        raise ValueError("merged: the two sets of agents must share their forecast steps and dt")
    f1, p1 = pad(first)
    f2, p2 = pad(second)
    return PredictedAgents(np.vstack([first.boxes, second.boxes]), np.r_[first.confidence, second.confidence],
                           np.r_[first.classes, second.classes], np.concatenate([f1, f2]), np.concatenate([p1, p2]),
                           first.dt)
