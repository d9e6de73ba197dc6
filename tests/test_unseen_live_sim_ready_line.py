"""`orchard-sim --live` says once its clock starts where it listens, where the robot starts and the
keys it publishes: before, it printed nothing until it stopped, and a localiser started on it with
a guessed --initial-pose (0,0,0 for the robot at (-3, 2)) was lost on all 119 scans of a 25 s run."""

import logging

from datasets.live_config import LiveConfig
from datasets.sim.live_node import LiveSimConfig, run_live_sim
from test_live_sim import Session


def test_the_live_robot_says_where_it_listens_starts_and_publishes(tmp_path, caplog):
    from datasets.sim import scenario_config

    session = Session()
    session.cfg = LiveConfig(listen=("tcp/127.0.0.1:7460",), namespace="robot3")
    with caplog.at_level(logging.INFO, logger="orchard.sim"):
        run_live_sim(scenario_config("orchard-rows"), session, LiveSimConfig(sensor="scan", duration_s=0.2), tmp_path)
    assert [r.getMessage() for r in caplog.records if r.name == "orchard.sim"] == [
        "ready (listening on tcp/127.0.0.1:7460): the robot starts at (-3.00, 2.00, 0.00) in the map (--initial-pose "
        "-3.00,2.00,0.00); publishing robot3/scan, robot3/odom and robot3/tf_static, driving from robot3/cmd_vel"]


def test_a_robot_without_mounts_says_its_tf_static_is_empty(tmp_path, caplog):
    # A world with tf_static mode omit sends empty TFMessages: the line said "publishing ... tf_static"
    # and a localiser then waited for mounts that never came ("scans wait for their mount on tf_static").
    import dataclasses

    from datasets.sim import scenario_config

    cfg = scenario_config("orchard-rows")
    cfg = dataclasses.replace(cfg, tf_static=dataclasses.replace(cfg.tf_static, mode="omit"))
    session = Session()
    session.cfg = LiveConfig(listen=("tcp/127.0.0.1:7460",))
    with caplog.at_level(logging.INFO, logger="orchard.sim"):
        run_live_sim(cfg, session, LiveSimConfig(sensor="scan", duration_s=0.2), tmp_path)
    assert [r.getMessage() for r in caplog.records if r.name == "orchard.sim"] == [
        "ready (listening on tcp/127.0.0.1:7460): the robot starts at (-3.00, 2.00, 0.00) in the map (--initial-pose "
        "-3.00,2.00,0.00); publishing scan, odom and tf_static (empty: tf_static mode omit), driving from cmd_vel"]
