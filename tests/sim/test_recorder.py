"""Recovery data: the steering noise perturbs the expert where it says, and no kept keyframe has a
perturbed future."""
import numpy as np
import pytest

from cogad.dataset.keyframes import keyframe_steps
from cogad.dataset.sample import SampleLayout
from cogad.sim.raster import BevSpec
from cogad.sim.recorder import SteeringNoise, record_episode


def test_noise_windows_are_reproducible_and_within_their_bounds():
    noise = SteeringNoise(peak_rad=0.08, every_s=8.0, duration_s=0.8)
    a, b = noise.offsets(5, 600), noise.offsets(5, 600)
    assert np.array_equal(a, b) and not np.array_equal(a, noise.offsets(6, 600))
    on = a != 0
    starts = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    assert 4 <= len(starts) <= 14  # about one window every 8 s over 60 s
    assert np.all((np.abs(a[on]) >= 0.4 * 0.08 - 1e-12) & (np.abs(a[on]) <= 0.08 + 1e-12))
    assert not SteeringNoise().offsets(5, 600).any()
    with pytest.raises(ValueError):
        SteeringNoise(peak_rad=0.5).validate()


def test_a_perturbed_episode_keeps_only_keyframes_with_an_unperturbed_future():
    layout, spec = SampleLayout(), BevSpec()
    clean = record_episode("highway", 3)
    noisy = record_episode("highway", 3, noise=SteeringNoise(peak_rad=0.08))
    assert clean.perturbed is not None and not clean.perturbed.any() and noisy.perturbed.any()
    n = min(clean.num_steps, noisy.num_steps)
    yaw_gap = np.abs(np.angle(np.exp(1j * (clean.states[:n, 0, 2] - noisy.states[:n, 0, 2]))))
    assert yaw_gap.max() > 0.05  # the expert was really turned off its course
    horizon = layout.future_steps * int(round(layout.future_dt_s / 0.1))
    kept = keyframe_steps(noisy, layout, spec)
    assert kept and len(kept) < len(keyframe_steps(clean, layout, spec))
    assert not any(noisy.perturbed[s + 1:s + horizon + 1].any() for s in kept)
    # some kept keyframes start from a perturbed state: the recovery the data is for
    assert any(noisy.perturbed[max(0, s - 10):s + 1].any() for s in kept)
