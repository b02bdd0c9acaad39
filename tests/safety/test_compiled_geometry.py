"""The compiled row kernels of densify and geometry against the numpy formulations they replaced."""
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from cogad.safety.densify import CRAWL_SPEED, densify, headings_from_velocity
from cogad.safety.geometry import arc_length, interp_rows


def numpy_headings(vx, vy, speed, initial, hold_below):
    """headings_from_velocity as numpy writes it: atan2, the held heading below the crawl, np.unwrap by
    half turns, the start shifted to the half turn nearest the initial heading."""
    yaw = np.arctan2(vy, vx)
    initial = np.broadcast_to(np.asarray(initial, float), yaw.shape[:1])
    held = initial.copy()
    for k in range(yaw.shape[1]):
        yaw[:, k] = np.where(speed[:, k] < hold_below, held, yaw[:, k])
        held = yaw[:, k]
    yaw = np.unwrap(yaw, axis=1, period=np.pi)
    return yaw + np.pi * np.round((initial - yaw[:, 0]) / np.pi)[:, None]


@pytest.mark.parametrize("seed", range(5))
def test_headings_are_numpys_with_crawls_reversals_and_initial_headings(seed):
    # bit for bit on this machine; within 1e-12 wherever numpy's atan2 and libm's differ in a last bit
    rng = np.random.default_rng(seed)
    n, s = 40, 31
    vx = rng.normal(0.0, 3.0, (n, s))
    vx[::3] = -np.abs(vx[::3])  # rows that mostly point backwards
    vy = rng.normal(0.0, 3.0, (n, s))
    speed = np.hypot(vx, vy) * (rng.random((n, s)) > 0.25)  # a quarter of the samples at a crawl
    initial = rng.normal(0.0, 3.0, n)
    np.testing.assert_allclose(headings_from_velocity(vx, vy, speed, initial, 0.5),
                               numpy_headings(vx, vy, speed, initial, 0.5), rtol=0, atol=1e-12)
    np.testing.assert_allclose(headings_from_velocity(vx, vy, speed, 1.0), numpy_headings(vx, vy, speed, 1.0, CRAWL_SPEED),
                               rtol=0, atol=1e-12)


def test_densify_derives_speed_curvature_acceleration_and_jerk_as_numpy_does():
    rng = np.random.default_rng(7)
    waypoints = np.cumsum(rng.normal(0.0, 1.5, (50, 6, 2)) + [4.0, 0.0], axis=1)
    waypoints[:5] = 0.0  # standing candidates: below the crawl everywhere
    dense = densify(waypoints, 0.5, 6.0, 0.1, 3.0)
    # the derivatives of the same positions, from the spline itself
    t = np.r_[0.0, 0.5 * np.arange(1, 7)]
    for row in (7, 20, 2):
        knots = np.vstack([np.zeros(2), waypoints[row]])
        spline = CubicSpline(t, knots, axis=0, bc_type=((1, np.array([6.0, 0.0])), (2, np.zeros(2))))
        v, a = spline(dense.t, 1), spline(dense.t, 2)
        speed = np.hypot(v[:, 0], v[:, 1])
        moving = speed > CRAWL_SPEED
        curvature = np.where(moving, (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / np.maximum(speed, CRAWL_SPEED) ** 3, 0.0)
        along = np.where(moving, (v * a).sum(1) / np.maximum(speed, CRAWL_SPEED), np.hypot(a[:, 0], a[:, 1]))
        np.testing.assert_allclose(dense.speed[row], speed, atol=1e-9)
        np.testing.assert_allclose(dense.curvature[row], curvature, atol=1e-8)
        np.testing.assert_allclose(dense.accel[row], along, atol=1e-8)
        np.testing.assert_allclose(dense.jerk[row], np.gradient(dense.accel[row], 0.1), atol=1e-12)


def test_interp_rows_is_np_interp_row_by_row_held_at_the_ends():
    rng = np.random.default_rng(3)
    rows, points, queries = 25, 30, 40
    x = np.cumsum(rng.uniform(0.1, 3.0, (rows, points)), axis=1) + rng.normal(0.0, 50.0, (rows, 1))
    x_new = rng.uniform(x[:, :1] - 5.0, x[:, -1:] + 5.0, (rows, queries))
    x_new[:, :3] = x[:, [0, 5, -1]]  # on the knots, the first and last included
    ys = [rng.normal(0.0, 10.0, (rows, points)) for _ in range(3)]
    got = interp_rows(x_new, x, *ys)
    assert len(got) == 3
    for y, values in zip(ys, got):
        for r in range(rows):
            np.testing.assert_allclose(values[r], np.interp(x_new[r], x[r], y[r]), rtol=0, atol=1e-12)
    # one sample per row: the value everywhere
    one = interp_rows(np.array([[-1.0, 0.0, 3.0]]), np.array([[0.0]]), np.array([[4.0]]))[0]
    np.testing.assert_array_equal(one, [[4.0, 4.0, 4.0]])


@pytest.mark.parametrize("shape", [(7, 2), (3, 7, 2), (2, 3, 7, 2), (4, 1, 2)])
def test_arc_length_sums_the_steps_of_every_polyline(shape):
    xy = np.random.default_rng(1).normal(0.0, 5.0, shape)
    steps = np.linalg.norm(np.diff(xy, axis=-2), axis=-1)
    expected = np.concatenate([np.zeros(steps.shape[:-1] + (1,)), np.cumsum(steps, axis=-1)], axis=-1)
    np.testing.assert_allclose(arc_length(xy), expected, rtol=1e-15, atol=1e-12)


def test_the_compiled_loops_refuse_shapes_they_would_read_past():
    # numba checks no bounds: a shape that does not fit is refused before the loop, never read
    with pytest.raises(ValueError):
        interp_rows(np.zeros((3, 2)), np.zeros((2, 3)), np.zeros((2, 3)))  # more query rows than rows
    with pytest.raises(ValueError):
        interp_rows(np.zeros((2, 2)), np.zeros((2, 3)), np.zeros((2, 4)))  # values of another length
    with pytest.raises(ValueError):
        interp_rows(np.zeros((2, 2)), np.zeros((2, 0)), np.zeros((2, 0)))  # no samples
    with pytest.raises(ValueError):
        headings_from_velocity(np.zeros((2, 5)), np.zeros((3, 5)), np.ones((2, 5)))
    with pytest.raises(ValueError):
        arc_length(np.zeros((4, 3)))
