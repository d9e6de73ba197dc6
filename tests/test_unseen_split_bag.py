"""A bag split over several storage files (ros2 bag record --max-bag-duration) reads whole from its
folder; one of its files given alone says what it is.

Before, orchard-odometry on the first .db3 of the 8 s orchard-rows bag split at 4 s ran on its 4 s
without a word (the folder's other file unread), and orchard-info described the file as a bag of
its own; the second file alone, without the /tf_static that the first holds, was refused with
'no extrinsic for the imu frame ... (static frames: none)' and nothing pointing at the folder.
"""

import shutil
from pathlib import Path

import yaml
from typer.testing import CliRunner

SPLIT_S = 4.0


def split_bag(source: Path, folder: Path, end_s: float = 8.0) -> Path:
    """`source` (a ROS 2 bag folder) up to `end_s`, written as two files at SPLIT_S into `folder`,
    with one metadata.yaml listing both as rosbag2 does; /tf_static in the first only."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    parts = [folder.parent / f"{folder.name}_part{k}" for k in range(2)]
    with AnyReader([source], default_typestore=store) as reader:
        start = reader.start_time
        writers = [Writer(p, version=8) for p in parts]
        for w in writers:
            w.open()
        out = [{}, {}]
        for conn, t_ns, raw in reader.messages():
            if (t_ns - start) * 1e-9 > end_s:
                break
            k = int((t_ns - start) * 1e-9 >= SPLIT_S)
            if conn.topic not in out[k]:
                out[k][conn.topic] = writers[k].add_connection(conn.topic, conn.msgtype, typestore=store)
            writers[k].write(out[k][conn.topic], t_ns, raw)
        for w in writers:
            w.close()
    folder.mkdir()
    infos = []
    for k, part in enumerate(parts):
        shutil.move(part / f"{part.name}.db3", folder / f"{folder.name}_{k}.db3")
        infos.append(yaml.safe_load((part / "metadata.yaml").read_text())["rosbag2_bagfile_information"])
        shutil.rmtree(part)
    merged = dict(infos[0])
    for k, info in enumerate(infos):
        info["files"][0]["path"] = f"{folder.name}_{k}.db3"
    merged["files"] = [info["files"][0] for info in infos]
    merged["relative_file_paths"] = [f["path"] for f in merged["files"]]
    merged["message_count"] = sum(info["message_count"] for info in infos)
    end_ns = infos[1]["starting_time"]["nanoseconds_since_epoch"] + infos[1]["duration"]["nanoseconds"]
    merged["duration"] = {"nanoseconds": end_ns - infos[0]["starting_time"]["nanoseconds_since_epoch"]}
    topics = {t["topic_metadata"]["name"]: t for t in infos[0]["topics_with_message_count"]}
    for t in infos[1]["topics_with_message_count"]:
        name = t["topic_metadata"]["name"]
        if name in topics:
            topics[name]["message_count"] += t["message_count"]
        else:
            topics[name] = t
    merged["topics_with_message_count"] = list(topics.values())
    (folder / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": merged}))
    return folder


def _split_sim_bag(tmp_path):
    from datasets.sim import cached_run

    return split_bag(cached_run("orchard-rows", 20.0, 0) / "bag", tmp_path / "split")


def test_the_folder_reads_whole_and_each_file_alone_says_it_is_one_part(tmp_path):
    from datasets.bags import BagReader

    folder = _split_sim_bag(tmp_path)
    with BagReader(folder) as bag:
        assert bag.split_part is None and bag.run_notes() == []
        assert bag.topics["/points"].count == 81 and len(bag.static_transforms().frames) == 4
    for k in range(2):
        with BagReader(folder / f"split_{k}.db3") as bag:
            line = f"split_{k}.db3 is file {k + 1} of the 2 of the bag {folder}: give the folder to read the whole recording"
            assert bag.notes == [line] and bag.run_notes() == [line]
            assert bag.topics["/points"].count == (40, 41)[k]  # scans at 0.0-3.9 s, 4.0-8.0 s


def test_orchard_odometry_on_one_file_warns_and_orchard_info_notes_it(tmp_path):
    from datasets.cli import info_app
    from slam.cli import odometry_app

    folder = _split_sim_bag(tmp_path)
    line = f"split_0.db3 is file 1 of the 2 of the bag {folder}: give the folder to read the whole recording"
    result = CliRunner().invoke(odometry_app, [str(folder / "split_0.db3"), "-o", str(tmp_path / "run")])
    assert result.exit_code == 0, result.output
    assert f"orchard-odometry: warning: {line}" in result.output.splitlines()
    info = CliRunner().invoke(info_app, [str(folder / "split_1.db3")], env={"COLUMNS": "400"})
    assert "note: " + line.replace("split_0.db3 is file 1", "split_1.db3 is file 2") in info.output.splitlines()
