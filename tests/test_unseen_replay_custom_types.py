"""orchard-replay on a bag with a vendor's own message type beside the standard ones. Before, the
whole replay was refused, 'topic /thing carries my_pkg/msg/Thing, which has no ROS 2 definition'
(the 15 s orchard-rows bag, seed 23, with such a topic added), unless every other topic was named with
--topics. Now the other topics go out and the left-out one is named; asked for by --topics, it is
refused as before."""

import logging
import shutil

import pytest

from datasets import live_codec as lc
from datasets.errors import TopicError
from datasets.live import LiveConfig, LiveSession
from datasets.replay import ReplayConfig, replay_bag
from test_replay import free_port, write_bag


def with_custom_topic(src, dst):
    """`src` copied with /thing (my_pkg/msg/Thing, a type no typestore knows) beside its topics."""
    from rosbags.rosbag2 import Reader, Writer
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg("int32 a", "my_pkg/msg/Thing"))
    shutil.rmtree(dst, ignore_errors=True)
    with Reader(src) as reader, Writer(dst, version=8) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
                                             serialization_format=c.ext.serialization_format,
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in reader.connections}
        thing = writer.add_connection("/thing", "my_pkg/msg/Thing", typestore=store)
        for conn, stamp, raw in reader.messages():
            writer.write(conns[conn.id], stamp, raw)
            if conn.topic == "/scan":
                writer.write(thing, stamp, store.serialize_cdr(store.types["my_pkg/msg/Thing"](a=1), "my_pkg/msg/Thing"))
    return dst


def test_the_other_topics_go_out_and_the_custom_one_is_named(tmp_path, caplog):
    bag = with_custom_topic(write_bag(tmp_path / "plain"), tmp_path / "bag")
    port = free_port()
    got = []
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",))) as rx, \
            LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as tx:
        rx.subscribe("/odom", lc.ODOMETRY, lambda item, arrival_ns: got.append(item))
        with caplog.at_level(logging.WARNING, logger="orchard.live"):
            summary = replay_bag(bag, tx, ReplayConfig(rate=5.0, wait_for_subscribers_s=5.0))
    assert summary["topics"] == {"/odom": 50, "/scan": 10, "/tf_static": 1}
    assert summary["not_published"] == {"/thing": "my_pkg/msg/Thing"}
    assert "/thing (my_pkg/msg/Thing) is not published: its type has no ROS 2 definition here" in [
        r.getMessage() for r in caplog.records]
    assert len(got) >= 45


def test_a_custom_topic_asked_for_is_refused(tmp_path):
    bag = with_custom_topic(write_bag(tmp_path / "plain"), tmp_path / "bag")
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{free_port()}",))) as tx:
        with pytest.raises(TopicError) as refused:
            replay_bag(bag, tx, ReplayConfig(topics=("/odom", "/thing")))
    assert str(refused.value) == ("topic /thing carries my_pkg/msg/Thing, which has no ROS 2 definition here: "
                                  "it cannot be published")
