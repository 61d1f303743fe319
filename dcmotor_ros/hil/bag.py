# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The run's rosbag2: every HIL evaluation's messages and one record per evaluation.

Written with the ``rosbags`` library (no hand-written container format): rosbag2 metadata
version 9, storage ``mcap`` (Jazzy's default; the summary carries the statistics record that
``ros2 bag info`` reads) or ``sqlite3``.  Topics, for each rig namespace ``<ns>`` (``''`` for a
rig in the root namespace):

=============================  ==========================  ====================================
topic                          type                        one message per
=============================  ==========================  ====================================
``<ns>/setpoint``              std_msgs/msg/Float64        evaluation: the step, rad/s
``<ns>/motor/velocity``        std_msgs/msg/Float64        tick: tacho-measured, rad/s
``<ns>/motor/current``         std_msgs/msg/Float64        tick: sensor-measured, A
``<ns>/motor/voltage_command`` std_msgs/msg/Float64        tick: the controller's answer, V
``<ns>/motor/joint_states``    sensor_msgs/msg/JointState  tick: true position/velocity/torque
``/ga_tuner/evaluation``       diagnostic_msgs/msg/        evaluation (see below)
                               DiagnosticStatus
=============================  ==========================  ====================================

Every message is stamped (bag receive time) with the rig's *simulation* time of the tick it
belongs to: a measurement with the tick it was taken at, a command with the tick it answers, the
setpoint with the first tick it was in effect, the evaluation record with the last tick of its
recording.  Each rig keeps its own simulation clock (monotonic across resets), so one rig's
stamps never overlap within itself; two rigs' stamps interleave.

The evaluation record is a DiagnosticStatus (readable by ``ros2 topic echo``, rqt and any
rosbag2 tool without custom messages): ``level`` OK for a valid evaluation, WARN for a gain set
the controller rejected, ERROR for one that failed; ``name`` ``ga_tuner/evaluation``;
``hardware_id`` the rig namespace; ``message`` the status and reason; ``values`` KeyValue pairs
``generation, individual, kp, ki, kd, wd, cost, status, reason, rig, source, attempts,
start_ns, end_ns, samples, wall_s`` and ``metric.<name>`` for each step-response metric.  Floats
are written with ``repr`` so they read back bit for bit: re-scoring the recording between
``start_ns`` and ``end_ns`` of the rig reproduces ``cost`` exactly (tested).

The writer is thread-safe (rig threads write concurrently) and :meth:`BagWriter.close` is
idempotent; a tuner closes it from its SIGINT/SIGTERM path, so an interrupted run leaves a valid
bag with everything recorded so far.  A process killed with SIGKILL leaves no summary: the
container writer keeps the open chunk in memory.
"""

from __future__ import annotations

import math
import os
import threading
from typing import Iterable

import numpy as np
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .records import Evaluation, Recording

__all__ = ['BagWriter', 'read_evaluations', 'read_recording', 'bag_topics', 'STORAGES',
           'EVALUATION_TOPIC', 'RIG_TOPICS']

STORAGES = ('mcap', 'sqlite3')
EVALUATION_TOPIC = '/ga_tuner/evaluation'
#: Rig topics (relative to the rig namespace) and their message types.
RIG_TOPICS = {
    'setpoint': 'std_msgs/msg/Float64',
    'motor/velocity': 'std_msgs/msg/Float64',
    'motor/current': 'std_msgs/msg/Float64',
    'motor/voltage_command': 'std_msgs/msg/Float64',
    'motor/joint_states': 'sensor_msgs/msg/JointState',
}
_STATUS = 'diagnostic_msgs/msg/DiagnosticStatus'
_LEVEL = {'valid': 0, 'rejected': 1, 'failed': 2, 'aborted': 2, 'tripped': 2}
_TYPES = get_typestore(Stores.ROS2_JAZZY)
_INF = QosTime(sec=9223372036, nsec=854775807)
_QOS = Qos(history=QosHistory.KEEP_LAST, depth=1000, reliability=QosReliability.RELIABLE,
           durability=QosDurability.VOLATILE, deadline=_INF, lifespan=_INF,
           liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_INF,
           avoid_ros_namespace_conventions=False)
_INT_KEYS = ('generation', 'individual', 'attempts', 'start_ns', 'end_ns', 'samples')
_FLOAT_KEYS = ('cost', 'wall_s')
_STR_KEYS = ('status', 'reason', 'rig', 'source')
#: Keys later than the first bags: read with their defaults when absent.
_OPTIONAL_KEYS = {'initial_velocity': float, 'breach_tick': int, 'end_tick': int}


def _topic(rig: str, name: str) -> str:
    return f'{rig.rstrip("/")}/{name}' if rig else f'/{name}'


def _stamp(ns: int):
    T = _TYPES.types['builtin_interfaces/msg/Time']
    return T(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


class BagWriter:
    """
    A rosbag2 being recorded: open on construction, closed by :meth:`close` or ``with``.

    Parameters
    ----------
    path : path-like
        Bag directory to create (must not exist).
    storage : str
        ``'mcap'`` (default) or ``'sqlite3'``.
    custom_data : dict, optional
        String pairs stored in ``metadata.yaml`` (objective, mode, seed...).

    Raises
    ------
    ValueError
        For an unknown storage.
    rosbags.rosbag2.WriterError
        When ``path`` exists.

    """

    def __init__(self, path: str | os.PathLike, storage: str = 'mcap',
                 custom_data: dict | None = None) -> None:
        if storage not in STORAGES:
            raise ValueError(f'storage: must be one of {", ".join(STORAGES)}, got {storage!r}')
        self.path = os.fspath(path)
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        self._writer.open()
        self._conns: dict[str, object] = {}
        self._lock = threading.Lock()
        self.closed = False
        self.counts: dict[str, int] = {}

    def _connection(self, topic: str, msgtype: str):
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=_TYPES,
                                               offered_qos_profiles=[_QOS])
            self._conns[topic] = conn
            self.counts[topic] = 0
        return conn

    def _write(self, topic: str, msgtype: str, stamp_ns: int, data: bytes) -> None:
        self._writer.write(self._connection(topic, msgtype), int(stamp_ns), data)
        self.counts[topic] += 1

    def write_recording(self, rec: Recording) -> None:
        """Write one evaluation's messages (raw bytes as received when the recording has them)."""
        F64 = _TYPES.types['std_msgs/msg/Float64']
        JS = _TYPES.types['sensor_msgs/msg/JointState']
        H = _TYPES.types['std_msgs/msg/Header']
        stamps = np.asarray(rec.stamps, dtype=np.int64)
        raw = rec.raw or {}
        out: list[tuple[str, str, int, bytes]] = []
        if len(stamps):
            out.append(('setpoint', RIG_TOPICS['setpoint'], int(stamps[0]), bytes(
                _TYPES.serialize_cdr(F64(data=float(rec.setpoint[0])), RIG_TOPICS['setpoint']))))
        for name, values in (('motor/velocity', rec.velocity), ('motor/current', rec.current),
                             ('motor/voltage_command', rec.voltage)):
            msgtype = RIG_TOPICS[name]
            blobs = raw.get(name)
            for k, s in enumerate(stamps):
                data = blobs[k] if blobs is not None else bytes(
                    _TYPES.serialize_cdr(F64(data=float(values[k])), msgtype))
                out.append((name, msgtype, int(s), data))
        blobs = raw.get('motor/joint_states')
        for k, s in enumerate(stamps):
            if blobs is not None:
                data = blobs[k]
            else:
                msg = JS(header=H(stamp=_stamp(int(s)), frame_id=''), name=['motor'],
                         position=np.array([rec.position[k]], dtype=float),
                         velocity=np.array([rec.velocity_true[k]], dtype=float),
                         effort=np.array([rec.effort[k]], dtype=float))
                data = bytes(_TYPES.serialize_cdr(msg, RIG_TOPICS['motor/joint_states']))
            out.append(('motor/joint_states', RIG_TOPICS['motor/joint_states'], int(s), data))
        with self._lock:
            if self.closed:
                raise RuntimeError(f'bag {self.path} is closed')
            for name, msgtype, s, data in out:
                self._write(_topic(rec.rig, name), msgtype, s, data)

    def write_evaluation(self, ev: Evaluation, stamp_ns: int | None = None) -> None:
        """Write the record of one evaluation on ``/ga_tuner/evaluation``."""
        KV = _TYPES.types['diagnostic_msgs/msg/KeyValue']
        S = _TYPES.types[_STATUS]
        values = {'generation': str(ev.generation), 'individual': str(ev.individual)}
        for name, g in zip(('kp', 'ki', 'kd', 'wd'), ev.gains):
            values[name] = repr(float(g))
        for key in _FLOAT_KEYS:
            values[key] = repr(float(getattr(ev, key)))
        for key in _STR_KEYS + _INT_KEYS[2:]:
            values[key] = str(getattr(ev, key))
        for key, kind in _OPTIONAL_KEYS.items():
            v = kind(getattr(ev, key))
            if v == v:  # not NaN: absent reads back as the default
                values[key] = repr(v)
        for name, v in ev.metrics.items():
            values[f'metric.{name}'] = repr(float(v))
        message = ev.status + (f': {ev.reason}' if ev.reason else '')
        msg = S(level=_LEVEL[ev.status], name='ga_tuner/evaluation', message=message,
                hardware_id=ev.rig,
                values=[KV(key=k, value=v) for k, v in values.items()])
        data = bytes(_TYPES.serialize_cdr(msg, _STATUS))
        with self._lock:
            if self.closed:
                raise RuntimeError(f'bag {self.path} is closed')
            self._write(EVALUATION_TOPIC, _STATUS, ev.end_ns if stamp_ns is None else stamp_ns,
                        data)

    def close(self) -> None:
        """Write the summary and metadata.yaml; safe to call twice and from a signal path."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            self._writer.close()

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _parse_evaluation(msg) -> Evaluation:
    kv = {v.key: v.value for v in msg.values}
    metrics = {k[len('metric.'):]: float(v) for k, v in kv.items() if k.startswith('metric.')}
    fields = {k: int(kv[k]) for k in _INT_KEYS}
    fields.update({k: float(kv[k]) for k in _FLOAT_KEYS})
    fields.update({k: kv[k] for k in _STR_KEYS})
    fields.update({k: kind(kv[k]) for k, kind in _OPTIONAL_KEYS.items() if k in kv})
    return Evaluation(gains=tuple(float(kv[n]) for n in ('kp', 'ki', 'kd', 'wd')),
                      metrics=metrics, **fields)


def read_evaluations(path: str | os.PathLike) -> list[Evaluation]:
    """Read every ``/ga_tuner/evaluation`` record of a bag, in the order written."""
    with Reader(os.fspath(path)) as reader:
        conns = [c for c in reader.connections if c.topic == EVALUATION_TOPIC]
        if not conns:
            return []
        return [_parse_evaluation(_TYPES.deserialize_cdr(data, _STATUS))
                for _, _, data in reader.messages(connections=conns)]


def bag_topics(path: str | os.PathLike) -> dict[str, tuple[str, int]]:
    """Return ``topic -> (message type, message count)`` from a bag's metadata."""
    with Reader(os.fspath(path)) as reader:
        return {name: (info.msgtype, info.msgcount) for name, info in reader.topics.items()}


def read_recording(path: str | os.PathLike, ev: Evaluation) -> Recording:
    """
    Read the recording of one evaluation back from a bag.

    The messages of the evaluation's rig stamped between ``ev.start_ns`` and ``ev.end_ns`` are
    collected per topic; the setpoint of each tick is the last setpoint message at or before it.

    Raises
    ------
    ValueError
        When the topics of the window do not hold one message per tick each.

    """
    want = {_topic(ev.rig, n): n for n in RIG_TOPICS}
    series: dict[str, list] = {n: [] for n in RIG_TOPICS}
    with Reader(os.fspath(path)) as reader:
        conns = [c for c in reader.connections if c.topic in want]
        if not conns:
            raise ValueError(f'no topics of rig {ev.rig!r} in {path}')
        for conn, stamp, data in reader.messages(connections=conns,
                                                 start=ev.start_ns, stop=ev.end_ns + 1):
            name = want[conn.topic]
            series[name].append((stamp, _TYPES.deserialize_cdr(data, conn.msgtype)))
    # Setpoint messages before the window's first tick also hold; none is written before it.
    for v in series.values():
        v.sort(key=lambda sm: sm[0])
    ticks = series['motor/velocity']
    stamps = np.array([s for s, _ in ticks], dtype=np.int64)
    for name in ('motor/current', 'motor/voltage_command', 'motor/joint_states'):
        got = np.array([s for s, _ in series[name]], dtype=np.int64)
        if got.shape != stamps.shape or np.any(got != stamps):
            raise ValueError(f'{name}: {got.size} messages for {stamps.size} ticks in the window')
    sp_t = np.array([s for s, _ in series['setpoint']], dtype=np.int64)
    sp_v = np.array([m.data for _, m in series['setpoint']], dtype=float)
    if sp_t.size == 0 or sp_t[0] > stamps[0]:
        raise ValueError('no setpoint in effect at the first tick of the window')
    setpoint = sp_v[np.searchsorted(sp_t, stamps, side='right') - 1]
    js = [m for _, m in series['motor/joint_states']]

    def first(arrs: Iterable) -> np.ndarray:
        return np.array([a[0] if len(a) else math.nan for a in arrs], dtype=float)

    return Recording(rig=ev.rig, stamps=stamps, setpoint=setpoint,
                     velocity=np.array([m.data for _, m in ticks], dtype=float),
                     current=np.array([m.data for _, m in series['motor/current']], dtype=float),
                     voltage=np.array([m.data for _, m in series['motor/voltage_command']],
                                      dtype=float),
                     position=first(m.position for m in js),
                     velocity_true=first(m.velocity for m in js),
                     effort=first(m.effort for m in js))
