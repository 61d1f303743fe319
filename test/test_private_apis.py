# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The private rclpy and rosbags interfaces the package relies on, each checked on its own.

rclpy 7.1 and rosbags 0.11.9 offer no public way to do these few things (the code says which
at each use).  A release that renames or reshapes one fails here, naming it, rather than
somewhere downstream with a puzzling symptom.
"""

import inspect
import re

import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2 import storage_mcap

from dcmotor_ros.hil import bag
from dcmotor_ros.ros.session import Session


@pytest.mark.ros
def test_rclpy_node_keeps_its_start_up_overrides():
    # dcmotor_ros.ros.params reads them to refuse an unknown key given at start-up.
    from rclpy.parameter import Parameter
    with Session() as session:
        node = session.add_node('overrides_probe', spun=False, use_global_arguments=False,
                                cli_args=['--ros-args', '-p', 'kp:=2.5', '-p', 'typo:=1'])
        given = node._parameter_overrides  # noqa: SLF001
        assert isinstance(given, dict)
        assert {'kp', 'typo'} <= set(given)
        assert isinstance(given['kp'], Parameter) and given['kp'].value == 2.5
        assert given['typo'].value == 1


@pytest.mark.ros
def test_rclpy_subscription_handle_takes_a_message():
    # dcmotor_ros.ros.polled takes samples itself, outside any executor.
    from std_msgs.msg import Float64
    with Session() as session:
        node = session.add_node('take_probe', spun=False)
        sub = node.create_subscription(Float64, 'take_probe_topic', lambda msg: None, 1)
        with sub.handle:
            assert sub.handle.take_message(sub.msg_type, sub.raw) is None  # nothing published


def test_rosbags_writer_storage_plugins_and_close():
    # dcmotor_ros.hil.bag swaps the mcap storage and rewrites the metadata text on close.
    assert Writer.STORAGE_PLUGINS[StoragePlugin.MCAP] is storage_mcap.McapWriter
    assert list(inspect.signature(storage_mcap.McapWriter.add_connection).parameters) == \
        ['self', 'connection', 'offered_qos_profiles']
    assert list(inspect.signature(storage_mcap.McapWriter.close).parameters) == \
        ['self', 'version', 'metadata']
    for name in ('Channel', 'write_channel', 'write_string'):
        assert callable(getattr(storage_mcap, name)), name


def test_rosbags_writer_internals_after_open(tmp_path):
    writer = Writer(tmp_path / 'b', version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    storage = writer.storage
    assert isinstance(storage.channels, list) and isinstance(storage.channel_stats, dict)
    assert hasattr(storage.chunk, 'bio') and hasattr(storage, 'schemas')
    writer.close()
    # The line the bag writer replaces with the real distribution.
    text = writer.metapath.read_text('utf8')
    assert re.search(bag._DISTRO_LINE, text), 'rosbags did not write "ros_distro: rosbags"'
