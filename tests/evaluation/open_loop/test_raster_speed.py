"""The non-learned speed estimate from the raster's dash shift."""
import numpy as np
import pytest

from cogad.dataset.keyframes import episode_samples
from cogad.dataset.sample import SampleLayout
from cogad.evaluation.open_loop.raster_speed import estimate_speed, estimate_speeds
from cogad.sim.raster import BEV_PRESETS, BevSpec

from tests.dataset.synthetic import constant_velocity_log


@pytest.mark.parametrize("speed", [4.0, 13.0, 22.0, 31.0])
@pytest.mark.parametrize("bev", sorted(BEV_PRESETS))
def test_the_dash_shift_gives_the_speed_to_within_a_pixel_per_interval(speed, bev):
    spec = BEV_PRESETS[bev]
    samples = episode_samples(constant_velocity_log(speed=speed), spec, SampleLayout())
    estimates = np.array([estimate_speed(s.raster, spec) for s in samples])
    pixel_over_long_interval = spec.resolution[0] / spec.history_s[0]
    assert np.all(np.abs(estimates - speed) < pixel_over_long_interval), estimates
    # the median over several keyframes is much better than one pixel
    assert abs(np.median(estimates) - speed) < 0.5 * pixel_over_long_interval


def test_no_dashes_no_estimate_and_the_median_stands_in():
    spec = BevSpec()
    samples = episode_samples(constant_velocity_log(speed=15.0), spec, SampleLayout())
    blank = np.zeros_like(samples[0].raster)
    assert estimate_speed(blank, spec) is None
    speeds, found = estimate_speeds(np.stack([samples[0].raster, blank, samples[1].raster]), spec)
    assert found.tolist() == [True, False, True]
    assert speeds[1] == pytest.approx(np.median(speeds[[0, 2]]))
