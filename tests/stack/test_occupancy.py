"""The sensor-occupancy agents: read off the raster they match the simulator's agents."""
import numpy as np
import pytest

from cogad.sim.simulator import HighwayEnvSimulator
from cogad.sim.raster import BevRenderer, BevSpec, SensorFrame
from cogad.sim.road_map import RoadMap
from cogad.stack.occupancy import (AGENT_MAX_BRAKE, MIN_PIXELS, _blobs, _edge_gain, _fitted_velocity, anchored,
                                   drivable_forecasts, ego_arc_history, merged, occupancy_agents, supported,
                                   unseen_detections)
from cogad.safety.types import PredictedAgents


def _observed(scene: str, seed: int):
    """The observation 2 s into an episode, the ego rolling on with zero controls among the traffic."""
    sim = HighwayEnvSimulator(scene, seed)
    for _ in range(20):
        sim.step(0.0, 0.0)
    return sim.observe()


@pytest.mark.parametrize("scene, seed", [("exit", 2_000_001), ("highway", 2_000_002)])
def test_occupancy_agents_match_the_simulators_agents(scene, seed):
    obs = _observed(scene, seed)
    occ = occupancy_agents(obs.raster, BevSpec(), obs.ego.speed)
    truth = obs.truth_agents
    inside = (np.abs(truth.boxes[:, 0]) < 27) & (np.abs(truth.boxes[:, 1]) < 13)
    assert inside.any(), "the scene should have traffic inside the raster"
    for box, future in zip(truth.boxes[inside], truth.futures[inside]):
        gaps = np.linalg.norm(occ.boxes[:, :2] - box[:2], axis=-1)
        k = int(np.argmin(gaps))
        assert gaps[k] < 0.5
        # the box covers the car, a pixel larger, and the velocity is the car's
        assert box[3] <= occ.boxes[k, 3] <= box[3] + 1.6 and box[4] <= occ.boxes[k, 4] <= box[4] + 1.6
        truth_velocity = (future[0, 0, :2] - box[:2]) / truth.dt
        occ_velocity = (occ.futures[k, 0, 0, :2] - occ.boxes[k, :2]) / occ.dt
        assert np.linalg.norm(occ_velocity - truth_velocity) < 1.5
    assert occ.count == occ.futures.shape[0] and occ.futures.shape[1] == 3 and np.allclose(occ.mode_probs.sum(1), 1.0)


def test_blobs_are_the_connected_pixels_of_each_car_in_raster_order_with_their_edge_contact():
    """Each blob is read once, grouped from one labelling: its pixel centres in the raster's row-major
    order (the order its pose and centroid sum them in), corner-touching pixels one blob, blobs below
    MIN_PIXELS dropped, and a blob that touches the raster's edges says which: front or back, left or right."""
    channel = np.zeros((12, 9), bool)
    channel[3:5, 2:5] = True  # inside
    channel[5, 5] = True  # touches the one above at a corner: the same blob
    channel[0:2, 6:9] = True  # the top and right edges
    channel[9, 0:3] = True  # the left edge
    channel[11, 5] = channel[10, 5] = True  # bottom edge, two pixels: below MIN_PIXELS
    assert MIN_PIXELS == 3
    centres = np.arange(12 * 9 * 2, dtype=float).reshape(12, 9, 2)
    from scipy import ndimage
    labels, count = ndimage.label(channel, structure=np.ones((3, 3), bool))
    expected = []
    for k in range(1, count + 1):  # the mask of each label over the whole raster
        mask = labels == k
        if mask.sum() >= MIN_PIXELS:
            expected.append((centres[mask], (bool(mask[0].any() or mask[-1].any()), bool(mask[:, 0].any() or mask[:, -1].any()))))
    blobs = _blobs(channel, centres)
    assert len(blobs) == len(expected) == 3
    for (pts, edge), (want, want_edge) in zip(blobs, expected):
        np.testing.assert_array_equal(pts, want)
        assert edge == want_edge
    assert [len(pts) for pts, _ in blobs] == [6, 7, 3]
    assert [edge for _, edge in blobs] == [(True, True), (False, False), (False, True)]
    assert _blobs(np.zeros((4, 4), bool), centres[:4, :4]) == []


def test_a_blob_is_cut_only_where_it_reaches_the_rasters_last_pixel_on_that_axis():
    """A car whose pixels end one row or column short of the raster's edge is whole: its centroid
    moves with it, and only the axis whose edge a blob reaches doubles its centroid's velocity. (The
    gain once tested the pixel centres in metres against the ranges' ends less a pixel, which the
    centres' one-pixel shift made true on the back edge's and the right edge's last two rows and
    columns.)"""
    spec = BevSpec()
    centres = spec.pixel_centres()
    h, w = spec.height, spec.width
    for rows, cols, edges in ((slice(h - 8, h - 1), slice(40, 44), (False, False)),  # one row short of the back
                              (slice(h - 7, h), slice(40, 44), (True, False)),  # on the back edge
                              (slice(60, 67), slice(w - 5, w - 1), (False, False)),  # one column short of the right
                              (slice(60, 67), slice(w - 4, w), (False, True)),  # on the right edge
                              (slice(0, 7), slice(0, 4), (True, True))):  # the front-left corner
        channel = np.zeros((h, w), bool)
        channel[rows, cols] = True
        (_, found), = _blobs(channel, centres)
        assert found == edges
        np.testing.assert_array_equal(_edge_gain(found), np.where(edges, 2.0, 1.0))


def test_the_fitted_velocity_is_the_least_squares_slope():
    rng = np.random.default_rng(0)
    for k in (2, 3, 4):
        t = -np.arange(k)[::-1] * 0.1
        xy = rng.normal(size=(k, 2)) * 5
        np.testing.assert_allclose(_fitted_velocity(t, xy), np.polyfit(t, xy, 1)[0], rtol=1e-9, atol=1e-9)


def test_empty_raster_and_wrong_shape():
    spec = BevSpec()
    empty = occupancy_agents(np.zeros((spec.num_channels, spec.height, spec.width), bool), spec, 10.0)
    assert empty.count == 0
    with pytest.raises(ValueError, match="does not match the BEV spec"):
        occupancy_agents(np.zeros((3, 10, 10)), spec, 10.0)


def test_merged_pads_modes():
    a = PredictedAgents(np.zeros((2, 5)), np.ones(2), np.zeros(2, int), np.zeros((2, 6, 6, 3)), np.full((2, 6), 1 / 6))
    b = PredictedAgents(np.ones((1, 5)), np.ones(1), np.zeros(1, int), np.ones((1, 1, 6, 3)), np.ones((1, 1)))
    m = merged(a, b)
    assert m.count == 3 and m.futures.shape == (3, 6, 6, 3)
    assert np.allclose(m.mode_probs[2], [1, 0, 0, 0, 0, 0]) and np.allclose(m.futures[2], 1.0)
    assert merged(a, PredictedAgents.empty()).count == 2


def test_the_detections_of_cars_the_sensor_sees_whole_are_told_from_the_rest():
    """Of four detections, the two on a blob's car (each the other's nearest, within the anchoring
    radius) go; one far from every blob, and one beside a blob cut by the raster's edge, stay."""
    spec = BevSpec()
    blobs = np.array([[20.0, 4.0, 0.0, 5.4, 2.4], [-10.0, -4.0, 0.0, 5.4, 2.4], [spec.x_range[1] - 1.0, 0.0, 0.0, 5.4, 2.4]])
    occupancy = PredictedAgents(blobs, np.ones(3), np.full(3, 2), np.repeat(blobs[:, None, None, :3], 6, 2), np.ones((3, 1)))
    seen = np.array([[20.4, 4.3, 0.0, 5.0, 2.0], [-10.3, -4.2, 0.0, 5.0, 2.0], [0.0, 12.0, 0.0, 5.0, 2.0],
                     [spec.x_range[1] - 1.5, 0.2, 0.0, 5.0, 2.0]])
    detections = PredictedAgents(seen, np.ones(4), np.zeros(4, int), np.repeat(seen[:, None, None, :3], 6, 2),
                                 np.ones((4, 1)))
    np.testing.assert_array_equal(unseen_detections(detections, occupancy, spec).boxes, seen[2:])
    assert unseen_detections(detections, PredictedAgents.empty(), spec).count == 4


def test_detections_over_empty_road_are_not_supported():
    obs = _observed("exit", 2_000_001)
    truth = obs.truth_agents
    inside = (np.abs(truth.boxes[:, 0]) < 27) & (np.abs(truth.boxes[:, 1]) < 13)
    real = truth.boxes[inside]
    ghost = np.array([[-10.0, -8.0, 0.0, 5.0, 2.0]])  # on empty road, well inside the raster
    far = np.array([[130.0, 0.0, 0.0, 5.0, 2.0]])  # beyond the raster (100 m ahead): the sensor cannot tell, kept
    boxes = np.vstack([real, ghost, far])
    n = len(boxes)
    agents = PredictedAgents(boxes, np.ones(n), np.zeros(n, int), np.repeat(boxes[:, None, None, :3], 6, 2), np.ones((n, 1)))
    keep = supported(agents, obs.raster, BevSpec())
    assert keep[: len(real)].all() and not keep[len(real)] and keep[-1]


def test_detections_are_anchored_on_the_sensors_measurement():
    """A detection off its car by a regression error (here 0.4 m along, 1.2 m across: the size the
    learned detector makes) is moved onto the blob the sensor sees, forecasts included; a detection
    with no blob near it, and the second of two detections on one blob, stay where they are."""
    obs = _observed("exit", 2_000_001)
    spec = BevSpec()
    occ = occupancy_agents(obs.raster, spec, obs.ego.speed)
    truth = obs.truth_agents
    inside = (truth.boxes[:, 0] > spec.x_range[0] + 5) & (truth.boxes[:, 0] < spec.x_range[1] - 5) \
        & (np.abs(truth.boxes[:, 1]) < spec.y_range[1] - 5)
    real = truth.boxes[inside]
    assert len(real) >= 2
    error = np.array([0.4, 1.2])
    shifted = real.copy()
    shifted[:, :2] += error
    twin = shifted[:1].copy()
    twin[0, :2] += 0.8  # a second, worse detection of the first car
    ghost = np.array([[60.0, -20.0, 0.0, 5.0, 2.0]])  # nothing near it
    boxes = np.vstack([shifted, twin, ghost])
    n = len(boxes)
    # forecasts at each car's own velocity (drivable from the speed the blob measures), 10 m/s for the others
    step = np.tile([5.0, 0.0, 0.0], (n, 1))
    step[:len(real), :2] = truth.futures[inside][:, 0, 0, :2] - real[:, :2]
    futures = np.repeat(boxes[:, None, None, :3], 6, 2) + np.arange(1, 7)[None, None, :, None] * step[:, None, None, :]
    detections = PredictedAgents(boxes, np.ones(n), np.zeros(n, int), futures, np.ones((n, 1)))
    moved = anchored(detections, occ, spec)
    k = len(real)
    # within the blob's own quantisation (pixels of 0.8 x 0.5 m: the occupancy test allows 1 m)
    assert np.linalg.norm(moved.boxes[:k, :2] - real[:, :2], axis=1).max() < 0.75 < np.hypot(*error)
    # the forecasts move with their box, shapes kept; heading and size are the network's
    np.testing.assert_allclose(moved.futures[:k, ..., :2] - moved.boxes[:k, None, None, :2],
                               futures[:k, ..., :2] - boxes[:k, None, None, :2], atol=1e-9)
    np.testing.assert_array_equal(moved.boxes[:, 2:], boxes[:, 2:])
    np.testing.assert_array_equal(moved.boxes[k:], boxes[k:])
    np.testing.assert_array_equal(moved.futures[k:], futures[k:])
    # as the stack screens them: inside the raster, only each blob's match is kept (the twin and
    # the ghost go; every car stays, on its blob); a detection where the raster ends is kept
    edge = np.array([[spec.x_range[1] - 1.0, real[0, 1], 0.0, 5.0, 2.0]])
    with_edge = PredictedAgents(np.vstack([boxes, edge]), np.ones(n + 1), np.zeros(n + 1, int),
                                np.concatenate([futures, np.repeat(edge[:, None, None, :3], 6, 2)]), np.ones((n + 1, 1)))
    screened = anchored(with_edge, occ, spec, drop_unmatched=True)
    assert screened.count == k + 1
    np.testing.assert_allclose(screened.boxes[:k], moved.boxes[:k])
    np.testing.assert_array_equal(screened.boxes[k], edge[0])


def test_a_resting_square_blob_is_not_forecast_across_the_ego_lane():
    """A blob about as long as wide (a barrier where a ramp ends) has no long axis to trust: when it
    does not move, its faster and slower modes lie along the ego's travel. Along an axis read off a
    square blob (here 1.6 rad) they walked it sideways into the ego's lane at 1.5 m/s."""
    spec = BevSpec()
    raster = np.zeros((spec.num_channels, spec.height, spec.width), np.float32)
    centres = spec.pixel_centres()
    blob = (np.abs(centres[..., 0] - 40.0) < 1.0) & (np.abs(centres[..., 1] + 4.0) < 1.0)
    for h in spec.history_s:
        raster[spec.channel_names.index(f"agents_t-{h:.1f}")][blob] = 1.0
    occ = occupancy_agents(raster, spec, ego_speed=0.0)
    assert occ.count == 1
    lateral = np.abs(occ.futures[0, :, :, 1] - occ.boxes[0, 1])
    assert lateral.max() < 0.05
    along = occ.futures[0, :, -1, 0] - occ.boxes[0, 0]
    assert along.max() > 4.0 and along.min() > -0.05  # the faster mode kept, along the road (no slower than still)


def _drawn_blob(spec, half_length, half_width, centre_at):
    """A raster with one box drawn in every history frame, centred at centre_at(h) (h: seconds ago)."""
    raster = np.zeros((spec.num_channels, spec.height, spec.width), np.float32)
    centres = spec.pixel_centres()
    for h in spec.history_s:
        x, y = centre_at(h)
        box = (np.abs(centres[..., 0] - x) < half_length) & (np.abs(centres[..., 1] - y) < half_width)
        raster[spec.channel_names.index(f"agents_t-{h:.1f}")][box] = 1.0
    return raster


def test_a_slow_blob_keeps_only_its_motion_along_its_axis():
    """Below twice the fit's quantisation error a blob's measured direction is noise: a square blob
    whose pixels shifted by a pixel across the ego's lane in 0.3 s (1.7 m/s, as a standing barrier's
    do while the ego drifts in its lane) is not forecast sideways, and a car creeping along its axis
    keeps its creep with no sideways part. A blob that clearly moves keeps its direction."""
    spec = BevSpec()
    lateral_px = spec.resolution[1]
    square = occupancy_agents(_drawn_blob(spec, 1.0, 1.0, lambda h: (40.0, -4.0 - lateral_px * (h > 0.15))), spec, 0.0)
    assert square.count == 1
    assert np.abs(square.futures[0, :, :, 1] - square.boxes[0, 1]).max() < 0.05
    creeping = occupancy_agents(_drawn_blob(spec, 2.5, 1.0, lambda h: (40.0 - 2.0 * h, -4.0 - lateral_px * (h > 0.15))),
                                spec, 0.0)
    ahead = creeping.futures[0, :, -1] - np.r_[creeping.boxes[0, :2], 0.0]
    assert np.abs(ahead[:, 1]).max() < 0.05
    assert ahead[:3, 0].max() > 4.0  # its creep (and the faster mode) forward kept
    crossing = occupancy_agents(_drawn_blob(spec, 2.5, 1.0, lambda h: (40.0, -4.0 - 6.0 * h)), spec, 0.0)
    assert (crossing.futures[0, 0, -1, 1] - crossing.boxes[0, 1]) > 10.0  # 6 m/s across: kept


def test_a_car_driving_into_the_raster_from_its_edge_is_forecast_the_way_it_drives():
    """A car crossing 15 m ahead of an ego at 10 m/s, coming from the right at 8 m/s, cut by the
    raster's edge in every frame. Its motion was fitted from whole blobs only, of which it has
    none, so it was taken to move with the ego: forecast 30 m along the ego's lane in 3 s, while it
    crossed it (intersection 2 000 189). Fitted through its cut centroids, whose motion across the
    edge is half the car's (the part in view grows from the edge), it is forecast across at about
    its speed, never along."""
    spec = BevSpec()
    edge = spec.y_range[0]
    raster = _drawn_blob(spec, 1.0, 2.5, lambda h: (15.0 + 10.0 * h, edge + 1.0 - 8.0 * h))
    occ = occupancy_agents(raster, spec, 10.0)
    assert occ.count == 1
    moved = occ.futures[0, 0, -1, :2] - occ.boxes[0, :2]
    assert 6.0 * 3.0 < moved[1] < 10.0 * 3.0  # across, the way it drives, at 8 m/s give or take the pixels
    assert abs(moved[0]) < 3.0  # and not along the ego's lane at the ego's speed


def test_a_forecast_that_stops_faster_than_a_car_can_is_driven_as_a_car_can():
    """A detection of a car measured at 26 m/s with a mode that stands still within the second (as
    the learned forecaster gives at the raster's far edge) brakes at most as hard as a car can, along
    its own path; a mode at the measured speed is left as it is."""
    t = np.arange(1, 7) * 0.5
    cruising = np.stack([93.0 + 26.0 * t, np.zeros(6), np.zeros(6)], -1)
    standing = np.stack([np.full(6, 93.3), np.zeros(6), np.zeros(6)], -1)
    out = drivable_forecasts(np.array([93.0, 0.0]), np.stack([cruising, standing]), 26.0, 0.5)
    np.testing.assert_array_equal(out[0], cruising)
    x = np.r_[93.0, out[1, :, 0]]
    speed = np.diff(x) / 0.5
    assert (speed >= 0).all() and speed[0] >= 26.0 - AGENT_MAX_BRAKE * 0.5 - 1e-9
    assert np.diff(np.r_[26.0, speed]).min() >= -AGENT_MAX_BRAKE * 0.5 - 1e-9
    assert x[-1] > 120.0  # a hard stop, far beyond where the mode stood
    assert np.allclose(out[1, :, 1], 0.0)


def test_anchoring_retimes_the_forecasts_of_a_detection_from_its_blobs_speed():
    obs = _observed("highway", 2_000_002)
    spec = BevSpec()
    occ = occupancy_agents(obs.raster, spec, obs.ego.speed)
    truth = obs.truth_agents
    k = int(np.argmin(np.where((truth.boxes[:, 0] > 10) & (truth.boxes[:, 0] < 80), np.abs(truth.boxes[:, 1]), np.inf)))
    box = truth.boxes[k:k + 1]
    speed = float(np.linalg.norm(truth.futures[k, 0, 0, :2] - box[0, :2]) / truth.dt)
    assert speed > 10.0
    standing = np.repeat(box[:, None, None, :3], 6, 2)  # a mode that stands still now
    moved = anchored(PredictedAgents(box, np.ones(1), np.zeros(1, int), standing, np.ones((1, 1))), occ, spec)
    first_step = float(np.linalg.norm(moved.futures[0, 0, 0, :2] - moved.boxes[0, :2]) / moved.dt)
    assert first_step >= speed - AGENT_MAX_BRAKE * moved.dt - 1.5  # within the blob's quantisation


def test_a_detection_read_back_to_front_is_forecast_the_way_its_blob_moves():
    """The car ahead drives away from the ego; a detection of it heading at the ego, with a mode
    that drives into the ego and one that drives away, keeps the second and takes the blob's own
    forecast for the first. A detection of a car that does not clearly move is left as it is."""
    obs = _observed("highway", 2_000_002)
    spec = BevSpec()
    occ = occupancy_agents(obs.raster, spec, obs.ego.speed)
    truth = obs.truth_agents
    k = int(np.argmin(np.where((truth.boxes[:, 0] > 10) & (truth.boxes[:, 0] < 80), np.abs(truth.boxes[:, 1]), np.inf)))
    box = truth.boxes[k:k + 1].copy()
    speed = float(np.linalg.norm(truth.futures[k, 0, 0, :2] - box[0, :2]) / truth.dt)
    assert speed > 10.0
    t = np.arange(1, 7)[:, None] * 0.5
    towards = np.c_[box[0, 0] - speed * t, np.full((6, 1), box[0, 1]), np.full((6, 1), np.pi)]
    away = np.c_[box[0, 0] + speed * t, np.full((6, 1), box[0, 1]), np.zeros((6, 1))]
    box[0, 2] = np.pi  # back to front
    detection = PredictedAgents(box, np.ones(1), np.zeros(1, int), np.stack([towards, away])[None],
                                np.full((1, 2), 0.5))
    moved = anchored(detection, occ, spec)
    blob = int(np.argmin(np.linalg.norm(occ.boxes[:, :2] - box[0, :2], axis=1)))
    np.testing.assert_allclose(moved.futures[0, 0], occ.futures[blob, 0])
    assert (np.diff(np.r_[moved.boxes[0, 0], moved.futures[0, 1, :, 0]]) > 0).all()  # the right-way mode drives on
    # on a blob that stands still, nothing is overruled
    raster = np.zeros((spec.num_channels, spec.height, spec.width), np.float32)
    centres = spec.pixel_centres()
    parked = (np.abs(centres[..., 0] - 40.0) < 2.5) & (np.abs(centres[..., 1]) < 1.0)
    for h in spec.history_s:
        raster[spec.channel_names.index(f"agents_t-{h:.1f}")][parked] = 1.0
    still = occupancy_agents(raster, spec, ego_speed=0.0)
    here = np.array([[40.0, 0.0, np.pi, 5.0, 2.0]])
    rolling = np.c_[40.0 - 1.0 * t, np.zeros((6, 1)), np.full((6, 1), np.pi)][None, None]
    kept = anchored(PredictedAgents(here, np.ones(1), np.zeros(1, int), rolling, np.ones((1, 1))), still, spec)
    assert (np.diff(np.r_[kept.boxes[0, 0], kept.futures[0, 0, :, 0]]) < 0).all()


def test_cars_are_read_off_the_raster_where_they_are_and_never_smaller_than_they_are():
    """The renderer's pixels lie half a pixel behind and right of where the raster's indices alone
    would put them (PIL's pixel spans [c, c + 1)); read as if they did not, every car was placed
    0.47 m forward-left of itself. Its size is read a pixel large on purpose (a margin kept, see
    occupancy_agents), never smaller than the car. 300 cars at random poses, ego at rest."""
    spec = BevSpec()
    renderer = BevRenderer(spec, RoadMap((), np.zeros(0, np.int8), np.zeros((0, 4, 2)), np.zeros((0, 2, 2))))
    rng = np.random.default_rng(7)
    errors = []
    for _ in range(300):
        box = np.array([rng.uniform(0, 80), rng.uniform(-18, 18), rng.uniform(-np.pi, np.pi), rng.uniform(4.5, 5.5),
                        rng.uniform(1.8, 2.2)])
        frame = SensorFrame(np.zeros(2), 0.0, box[None])
        occ = occupancy_agents(renderer.render([frame] * len(spec.history_s)).astype(np.float32), spec, 0.0)
        assert occ.count == 1
        errors.append(np.r_[occ.boxes[0, :2] - box[:2], occ.boxes[0, 3:] - box[3:]])
    errors = np.array(errors)
    assert np.abs(errors[:, :2].mean(axis=0)).max() < 0.05  # no offset
    assert np.percentile(np.linalg.norm(errors[:, :2], axis=1), 95) < 0.35
    assert (0.5 < errors[:, 2:].mean(axis=0)).all() and (errors[:, 2:].mean(axis=0) < 1.4).all()  # a pixel larger
    assert np.percentile(errors[:, 2:], 1, axis=0).min() > 0.0


def test_a_standing_car_seen_from_a_turning_ego_stands_still():
    """Each history frame is drawn in the ego frame of its own time: an ego turning at 0.4 rad/s (a
    roundabout) sees a standing car 20 m to its side sweep across its frames. With only the ego's
    forward travel added back the car moved at about 8 m/s; with the ego's arc taken out, it stands."""
    spec = BevSpec()
    renderer = BevRenderer(spec, RoadMap((), np.zeros(0, np.int8), np.zeros((0, 4, 2)), np.zeros((0, 2, 2))))
    speed, yaw_rate = 8.0, 0.4
    car = np.array([[5.0, 20.0, 0.3, 5.0, 2.0]])
    frames = []
    for h in spec.history_s:  # oldest first; the ego at -h on its arc, now at the origin heading +x
        turn = -yaw_rate * h
        xy = speed * np.array([np.sin(turn), 1.0 - np.cos(turn)]) / yaw_rate
        frames.append(SensorFrame(xy, turn, car))
    raster = renderer.render(frames).astype(np.float32)
    turned = occupancy_agents(raster, spec, speed, ego_history=ego_arc_history(spec.history_s, speed, yaw_rate))
    unturned = occupancy_agents(raster, spec, speed)
    assert turned.count == unturned.count == 1
    moved = lambda occ: np.linalg.norm(occ.futures[0, 0, 0, :2] - occ.boxes[0, :2]) / occ.dt  # noqa: E731
    assert moved(unturned) > 5.0
    assert moved(turned) < 1.0


def test_the_simulators_odometry_is_the_pose_each_history_frame_was_drawn_from():
    """Observation.ego_history: the ego's pose at each of the raster's frames, in the ego frame now;
    with it a standing car seen from the ego in a roundabout's ring stands still."""
    sim = HighwayEnvSimulator("roundabout", 2_000_004)
    for _ in range(25):
        sim.step(0.0, 0.3)  # steering left, the ego drives a circle
    obs = sim.observe()
    history = obs.ego_history
    assert history.shape == (len(BevSpec().history_s), 3)
    np.testing.assert_allclose(history[-1], 0.0, atol=1e-9)  # now is the origin
    assert history[0, 0] < -1.0 and history[0, 2] < -0.05  # 0.3 s ago: behind, heading further right
    with pytest.raises(ValueError, match="ego_history"):
        occupancy_agents(obs.raster, BevSpec(), obs.ego.speed, ego_history=history[:2])
