# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The bag records what rosbag2 records: the distro, the offered QoS, the type hashes.

Read back with an independent reader, the ``mcap`` package (test-only), besides rosbags and
plain YAML.  The live counterpart (profiles and hashes read from a running rig's graph) is in
test_tuner_hil.py.
"""

import sqlite3

import numpy as np
import pytest
import yaml
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.typesys import Stores, get_typestore

from dcmotor_ros.core.config import ControllerParams, PlantParams
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.hil import bag
from dcmotor_ros.hil.records import Evaluation, Recording

INF = QosTime(sec=9223372036, nsec=854775807)
#: What the graph reports for the simulator's measurement publishers (no history, no depth).
LATCHED = Qos(history=QosHistory.UNKNOWN, depth=0, reliability=QosReliability.RELIABLE,
              durability=QosDurability.TRANSIENT_LOCAL, deadline=INF, lifespan=INF,
              liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=INF,
              avoid_ros_namespace_conventions=False)
SENSOR = Qos(history=QosHistory.KEEP_LAST, depth=5, reliability=QosReliability.BEST_EFFORT,
             durability=QosDurability.VOLATILE, deadline=QosTime(sec=0, nsec=0),
             lifespan=QosTime(sec=1, nsec=500), liveliness=QosLiveliness.MANUAL_BY_TOPIC,
             liveliness_lease_duration=QosTime(sec=2, nsec=0),
             avoid_ros_namespace_conventions=True)
#: rosbag2's text of [LATCHED, SENSOR]: yaml-cpp block style, rosbag2's key order.
TEXT = '''- history: unknown
  depth: 0
  reliability: reliable
  durability: transient_local
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false
- history: keep_last
  depth: 5
  reliability: best_effort
  durability: volatile
  deadline:
    sec: 0
    nsec: 0
  lifespan:
    sec: 1
    nsec: 500
  liveliness: manual_by_topic
  liveliness_lease_duration:
    sec: 2
    nsec: 0
  avoid_ros_namespace_conventions: true'''
OFFERED = {'motor/velocity': [LATCHED, SENSOR], 'motor/current': [LATCHED],
           'motor/joint_states': [LATCHED], 'motor/voltage_command': [SENSOR]}


def _write(path, storage='mcap', **kwargs):
    resp = simulate(PlantParams(), ControllerParams(), np.array([[9.917, 7.689, 3.804, 2.019]]),
                    Scenario(horizon=0.05))
    rec = Recording.from_response(resp, 0, '/rig0', 1_700_000_000_000_000_000)
    ev = Evaluation(generation=0, individual=0, gains=(9.917, 7.689, 3.804, 2.019), cost=1.5,
                    rig='/rig0', start_ns=int(rec.stamps[0]), end_ns=int(rec.stamps[-1]),
                    samples=len(rec))
    with bag.BagWriter(path, storage, **kwargs) as writer:
        writer.write_recording(rec, OFFERED)
        writer.write_evaluation(ev)
    return rec


def _metadata(path):
    with open(path / 'metadata.yaml', encoding='utf-8') as fh:
        return yaml.safe_load(fh)['rosbag2_bagfile_information']


def test_qos_text_is_rosbag2s():
    assert bag.qos_yaml([LATCHED, SENSOR]) == TEXT
    assert bag.qos_yaml([]) == '[]'
    # Key order is part of the text; the values read back as rosbag2 wrote them.
    assert list(yaml.safe_load(TEXT)[0]) == [
        'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness',
        'liveliness_lease_duration', 'avoid_ros_namespace_conventions']


@pytest.mark.parametrize('storage', bag.STORAGES)
def test_metadata_yaml_has_distro_offered_qos_and_hashes(tmp_path, storage, monkeypatch):
    monkeypatch.delenv('ROS_DISTRO', raising=False)
    _write(tmp_path / 'b', storage)
    info = _metadata(tmp_path / 'b')
    assert info['ros_distro'] == 'jazzy'
    assert info['version'] == 9
    types = get_typestore(Stores.ROS2_JAZZY)
    topics = {t['topic_metadata']['name']: t['topic_metadata']
              for t in info['topics_with_message_count']}
    for name, profiles in OFFERED.items():
        meta = topics[f'/rig0/{name}']
        assert meta['offered_qos_profiles'] == yaml.safe_load(bag.qos_yaml(profiles)), name
        assert meta['type_description_hash'] == types.hash_rihs01(meta['type']), name
        assert meta['type_description_hash'].startswith('RIHS01_')
    # Nobody offered these on ROS in this bag (the setpoint left out on purpose).
    assert topics['/ga_tuner/evaluation']['offered_qos_profiles'] == []
    assert topics['/rig0/setpoint']['offered_qos_profiles'] == []
    # The start is the recording's clock, not 1970.
    assert info['starting_time']['nanoseconds_since_epoch'] == 1_700_000_000_000_000_000
    if storage == 'sqlite3':  # rosbag2 keeps a copy of metadata.yaml in the database
        db = sqlite3.connect(next((tmp_path / 'b').glob('*.db3')))
        try:
            (text,), = db.execute('SELECT metadata FROM metadata').fetchall()
        finally:
            db.close()
        assert yaml.safe_load(text)['ros_distro'] == 'jazzy'


def test_distro_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv('ROS_DISTRO', 'rolling')
    _write(tmp_path / 'b')
    assert _metadata(tmp_path / 'b')['ros_distro'] == 'rolling'
    _write(tmp_path / 'c', distro='humble')
    assert _metadata(tmp_path / 'c')['ros_distro'] == 'humble'


def test_mcap_channels_read_by_the_mcap_package(tmp_path, monkeypatch):
    mcap_reader = pytest.importorskip(
        'mcap.reader', reason='the mcap package (requirements-test.txt) is not installed')
    monkeypatch.setenv('ROS_DISTRO', 'jazzy')
    rec = _write(tmp_path / 'b')
    path = next((tmp_path / 'b').glob('*.mcap'))
    types = get_typestore(Stores.ROS2_JAZZY)
    with open(path, 'rb') as fh:
        reader = mcap_reader.make_reader(fh)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        for name in bag.RIG_TOPICS:
            ch = channels[f'/rig0/{name}']
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == 'cdr' and schema.encoding == 'ros2msg'
            assert set(ch.metadata) == {'offered_qos_profiles', 'topic_type_hash'}, name
            assert ch.metadata['offered_qos_profiles'] == bag.qos_yaml(OFFERED.get(name, []))
            assert ch.metadata['topic_type_hash'] == types.hash_rihs01(schema.name)
        assert channels['/rig0/motor/velocity'].metadata['offered_qos_profiles'] == TEXT
        assert channels['/ga_tuner/evaluation'].metadata['offered_qos_profiles'] == '[]'
        # The copy of metadata.yaml rosbag2 keeps in the file says the distro too.
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        assert yaml.safe_load(records['rosbag2']['serialized_metadata'])['ros_distro'] == \
            'jazzy'
        # Every message is there, stamped with the recording's clock.
        stamps = [m.log_time for _, ch, m in reader.iter_messages(
            topics=['/rig0/motor/joint_states'])]
    assert stamps == [int(s) for s in rec.stamps]
    assert summary.statistics.message_count == 4 * len(rec) + 2  # + setpoint, record
