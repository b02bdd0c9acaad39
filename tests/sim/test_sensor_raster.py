"""The safety layer's own sensor raster: the network's raster widened, rendered from the same frames."""
import numpy as np
import pytest

from cogad import shipped_checkpoint
from cogad.evaluation.closed_loop.planners import PLANNERS
from cogad.evaluation.closed_loop.runner import EpisodeSpec, make_planner
from cogad.sim.raster import BEV_PRESETS, BevSpec, widened
from cogad.sim.simulator import HighwayEnvSimulator
from cogad.stack.planner import SENSOR_LATERAL_M, safety_sensor_spec


@pytest.mark.parametrize("preset", ["highway", "paper"])
def test_a_widened_spec_keeps_the_resolution_and_adds_whole_columns_on_each_side(preset):
    spec = BEV_PRESETS[preset]
    wide = widened(spec, 48.0)
    assert wide.resolution == pytest.approx(spec.resolution)
    assert wide.x_range == spec.x_range and wide.height == spec.height and wide.history_s == spec.history_s
    assert wide.y_range[0] <= -48.0 and wide.y_range[1] >= 48.0
    # the network's columns sit at a whole-pixel offset inside the wide raster
    offset = (wide.y_range[1] - spec.y_range[1]) / spec.resolution[1]
    assert offset == pytest.approx(round(offset))
    assert (wide.height * wide.width) % 8 == 0
    assert widened(spec, 1.0) == spec  # no narrower than the spec itself


def test_an_odd_height_still_gets_a_bit_packable_raster():
    wide = widened(BevSpec(height=151, width=96), 40.0)
    assert (wide.height * wide.width) % 8 == 0 and wide.y_range[0] <= -40.0 and wide.y_range[1] >= 40.0


def test_the_sensor_raster_is_the_network_raster_with_more_road_and_traffic_on_each_side():
    network = BevSpec()
    sensor = safety_sensor_spec(network)
    assert sensor.y_range == (-SENSOR_LATERAL_M, SENSOR_LATERAL_M)
    sim = HighwayEnvSimulator("roundabout", 2_000_186, sensor_spec=sensor)
    column = int(round((sensor.y_range[1] - network.y_range[1]) / network.resolution[1]))
    wider = False
    for _ in range(3):
        obs = sim.observe()
        assert obs.sensor_spec == sensor and obs.sensor_raster.shape == (network.num_channels, sensor.height, sensor.width)
        crop = obs.sensor_raster[:, :, column:column + network.width]
        # every car drawn alike; the map alike but within two columns of the network raster's edges,
        # where PIL rasterises a line that leaves the image from other pixel ends
        agents = [i for i, name in enumerate(network.channel_names) if name.startswith("agents")]
        assert np.array_equal(crop[agents], obs.raster[agents])
        assert np.array_equal(crop[:, :, 2:-2], obs.raster[:, :, 2:-2])
        wider |= bool(obs.sensor_raster[agents].sum() > obs.raster[agents].sum())
        for _ in range(10):
            sim.step(0.0, 0.0)
    assert wider, "the roundabout's ring traffic should show beyond the network's raster"
    sim.close()


def test_no_sensor_raster_unless_asked_and_none_of_another_history():
    obs = HighwayEnvSimulator("highway", 2_000_000).observe()
    assert obs.sensor_raster is None and obs.sensor_spec is None
    with pytest.raises(ValueError, match="history_s"):
        HighwayEnvSimulator("highway", 2_000_000, sensor_spec=BevSpec(history_s=(0.2, 0.0)))


def test_the_planners_with_a_safety_layer_read_the_wider_sensor_and_the_others_none():
    specs = {name: make_planner(EpisodeSpec(name, "highway", 2_000_000, str(shipped_checkpoint()))).sensor_spec
             for name in PLANNERS}
    network = make_planner(EpisodeSpec("cogad-raw", "highway", 2_000_000, str(shipped_checkpoint()))).bev_spec
    for name in ("cogad-safe", "constant-velocity-safe", "expert-safe"):
        assert specs[name] == safety_sensor_spec(network), name
    for name in ("expert", "constant-velocity", "cogad-raw"):
        assert specs[name] is None, name
