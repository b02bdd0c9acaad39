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


def test_a_forced_stop_stands_the_expert_still_and_releases_it_on_a_keyframe():
    from cogad.sim.recorder import StopNoise

    layout, spec = SampleLayout(), BevSpec()
    clean = record_episode("intersection", 10001)
    stopped = record_episode("intersection", 10001, stops=StopNoise(due_by_s=6.0))
    assert clean.stopped is not None and not clean.stopped.any()
    forced = np.flatnonzero(stopped.stopped)
    assert len(forced) and np.all(np.diff(forced) == 1)  # one stop, in one piece
    first, last = forced[0], forced[-1]
    assert np.array_equal(stopped.perturbed, stopped.stopped)  # no steering noise asked for
    # the same run as without the stop until the stop
    assert np.allclose(clean.states[:first, 0], stopped.states[:first, 0])
    speed = stopped.states[:, 0, 3]
    assert speed[first - 1] < 12.0 and speed[last] == 0.0 and speed[last - 1] == 0.0
    assert np.all(np.diff(speed[first - 1:last + 1]) <= 0.4 + 1e-9)  # braking at 4 m/s^2, never speeding up
    assert speed[last + 10] > 1.0  # released, the expert drives on
    # the release is a keyframe, of a car standing with no acceleration, whose future is the expert's
    branch = keyframe_steps(stopped, layout, spec, after_first_stop=True)
    assert branch[0] == last and all(s >= last for s in branch)
    assert set(branch) <= set(keyframe_steps(stopped, layout, spec))
    assert keyframe_steps(clean, layout, spec, after_first_stop=True) == []


def test_stop_noise_refuses_nonsense():
    from cogad.sim.recorder import StopNoise

    assert not StopNoise().active
    for bad in (StopNoise(due_by_s=-1.0), StopNoise(due_by_s=0.5), StopNoise(due_by_s=6.0, brake_mps2=20.0),
                StopNoise(due_by_s=6.0, hold_s=0.0)):
        with pytest.raises(ValueError, match="stop"):
            bad.validate()
