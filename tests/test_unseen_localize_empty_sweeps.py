"""orchard-localize of a bag whose sweeps hold no point in the map's height band (a LiDAR whose
range ends at 0.45 m: every return dropped) said 'no scan of BAG lies within the odometry's time
span', sending the user to the clocks; now the line names the empty sweeps and the band."""

import numpy as np
import pytest
import yaml

from slam.errors import SlamError
from slam.localize_pipeline import run_localization


def test_a_bag_of_empty_sweeps_is_refused_naming_them_and_the_band(tmp_path):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 4.0, 2, lidar={"min_range_m": 0.4, "max_range_m": 0.45})
    world = yaml.safe_load((run / "world.yaml").read_text())
    start = np.array([*world["start"]["xy_m"], world["start"]["yaw_rad"]])
    with pytest.raises(SlamError) as error:
        run_localization(run / "ground_truth_map.yaml", run / "bag", tmp_path, initial_pose=start)
    assert str(error.value) == (f"no scan of {run / 'bag'} could be localised: all 40 sweeps had no point, or none "
                                "in the map's height band (0.2-2 m above the local ground)")
