"""The occupancy benchmark scores each forecast against where its car went (a check of the measuring
code on one short junction episode; the figures themselves are in docs/benchmarks.md)."""
import numpy as np

from cogad.benchmarks.bench_occupancy import run


def test_occupancy_benchmark_scores_both_settings_against_the_cars_own_future(tmp_path):
    md = tmp_path / "occupancy.md"
    rows = run(scenes=("intersection",), seeds=(2_000_000,), stride=5, max_ticks=40, markdown=str(md))
    straight, along = (np.array(rows["intersection"][name]) for name in ("straight", "lanes + odometry"))
    assert len(straight) == len(along) > 10  # the same cars, forecast both ways
    # minimum over modes never above the measured-speed mode's own error
    assert (straight[:, 2] <= straight[:, 3] + 1e-9).all() and (along[:, 2] <= along[:, 3] + 1e-9).all()
    assert (along[:, 4] >= 3).all() and (straight[:, 4] == 3).all()
    # junction traffic turns: along its lanes it is found where it went far more often
    assert along[:, 2].mean() < 0.5 * straight[:, 2].mean()
    assert "lanes + odometry" in md.read_text()
