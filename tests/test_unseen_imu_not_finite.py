"""IMU samples whose rates or accelerations are NaN or inf (a driver's glitch) are dropped and counted,
so are wheel odometry messages with a NaN or inf in their pose or twist.

Before, one such sample among the 1600 of an 8 s orchard-rows bag turned the preintegration to NaN:
numpy's 'RuntimeWarning: invalid value encountered in det', then 'orchard-odometry: error: internal
error (LinAlgError: SVD did not converge)', exit 1, with a gyro NaN or an accelerometer inf alike,
and with one /odom message whose x and linear twist were NaN.
"""

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from tests.conftest import copy_sim_bag
from test_bags import FORMAT_IDS, FORMATS, make_records

NOTES = ["2 messages on /imu dropped: a value not finite (NaN or inf)",
         "1 message on /odom dropped: a value not finite (NaN or inf)"]


def _spoiled(record, k):
    if k == 30:
        return dataclasses.replace(record, gyro=np.array([np.nan, 0.0, 0.0]))
    if k == 60:
        return dataclasses.replace(record, accel=np.array([0.0, 0.0, np.inf]))
    return record


@pytest.mark.parametrize("fmt, storage, name", FORMATS, ids=FORMAT_IDS)
def test_imu_and_odometry_samples_that_are_not_finite_are_dropped_and_counted(tmp_path, fmt, storage, name):
    records = make_records()
    imu = [r for t, r in records if t == "/imu"]
    odom = [r for t, r in records if t == "/odom"]
    spoiled = {id(r): _spoiled(r, k) for k, r in enumerate(imu)}
    spoiled[id(odom[5])] = dataclasses.replace(odom[5], linear_mps=np.array([np.nan, 0.0, 0.0]))
    with BagWriter(tmp_path / name, fmt=fmt, storage=storage) as writer:
        for topic, record in records:
            writer.write(topic, spoiled.get(id(record), record), record.stamp_ns)
    with BagReader(tmp_path / name) as bag:
        got = list(bag.records(["/imu", "/odom", "/points"]))
        notes = bag.dropped_notes()
    assert [r.stamp_ns for t, r in got if t == "/imu"] == [r.stamp_ns for k, r in enumerate(imu) if k not in (30, 60)]
    assert [r.stamp_ns for t, r in got if t == "/odom"] == [r.stamp_ns for k, r in enumerate(odom) if k != 5]
    assert notes == NOTES


def test_orchard_odometry_drops_the_sample_and_follows_the_plain_bag(tmp_path):
    from datasets.sim import cached_run
    from slam.cli import odometry_app

    run = cached_run("orchard-rows", 20.0, 0)
    count = [-1]

    def one_nan(topic, record):
        if topic == "/imu":
            count[0] += 1
            if count[0] == 800:
                record = dataclasses.replace(record, gyro=np.array([np.nan, 0.0, 0.0]))
        return [(topic, record)]

    summaries = []
    for bag, out in ((run / "bag", tmp_path / "plain"), (copy_sim_bag(run / "bag", tmp_path / "bag", one_nan), tmp_path / "nan")):
        result = CliRunner().invoke(odometry_app, [str(bag), "--end", "8", "--ground-truth", str(run / "ground_truth.tum"),
                                                   "-o", str(out)])
        assert result.exit_code == 0, result.output
        summaries.append(json.loads((out / "summary.json").read_text()))
    plain, dropped = summaries
    line = "1 message on /imu dropped: a value not finite (NaN or inf)"
    assert dropped["warnings"] == [line] and f"orchard-odometry: warning: {line}" in result.output.splitlines()
    assert dropped["mode"] == "lio" and dropped["resets"] == 0
    assert dropped["ate_rmse_m"] == pytest.approx(plain["ate_rmse_m"], abs=2e-3)
