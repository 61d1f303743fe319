# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The run's rosbag2: every HIL evaluation's messages and one record per evaluation.

Written with the ``rosbags`` library as ``ros2 bag record`` would write it: metadata version 9,
storage ``mcap`` or ``sqlite3``, ``ros_distro``, each topic's offered QoS and type hash.  Every
message is stamped with the rig's time of the tick it belongs to.  The evaluation record on
``/ga_tuner/evaluation`` is a DiagnosticStatus whose values (floats written with ``repr``) let
the recording between ``start_ns`` and ``end_ns`` be re-scored to the logged cost exactly.
The bag is split after every generation (:meth:`BagWriter.split`), each file closed and listed
in a ``metadata.yaml`` rewritten atomically, so a killed tuner leaves a readable bag of every
finished generation.  The readers go piece by piece (:mod:`~dcmotor_ros.hil.bagpieces`): a
piece that cannot be read is skipped with a warning naming it, the others are read.
:func:`read_step_tests` reads a bag back as step tests for identification.  Topics, record
fields and layout: docs/ga_tuner.md (The bag).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import threading
from io import BytesIO
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np
import yaml
from rosbags.interfaces import Qos, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
# Private: rosbags 0.11.9's public Writer cannot set the mcap channel metadata nor ros_distro.
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string
from rosbags.typesys import Stores, get_typestore

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core.errors import ConfigError, IdentificationError
from dcmotor_ros.core.identify import StepTest
from dcmotor_ros.core.simulate import Scenario

from .bagpieces import BagPieces
from .errors import BagError
from .records import Evaluation, Recording

__all__ = ['BagWriter', 'read_evaluations', 'read_recording', 'bag_topics', 'read_custom_data',
           'read_step_tests', 'step_test', 'controller_custom_data', 'qos_yaml', 'ros_distro',
           'STORAGES', 'EVALUATION_TOPIC', 'RIG_TOPICS', 'CONTROLLER_KEY', 'DEFAULT_ROS_DISTRO']

STORAGES = ('mcap', 'sqlite3')
#: A callable given one line per bag piece that cannot be read (and is skipped).
Warn = Callable[[str], None]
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
#: ``ros_distro`` of a bag written where ``ROS_DISTRO`` is not set.
DEFAULT_ROS_DISTRO = 'jazzy'
#: ``metadata.yaml`` custom data key holding the rigs' controller parameters (JSON), so that a
#: recording can be simulated again (identification) without the live nodes.
CONTROLLER_KEY = 'controller'
_INT_KEYS = ('generation', 'individual', 'attempts', 'start_ns', 'end_ns', 'samples')
_FLOAT_KEYS = ('cost', 'wall_s')
_STR_KEYS = ('status', 'reason', 'rig', 'source')
#: Keys later than the first bags: read with their defaults when absent.
_OPTIONAL_KEYS = {'initial_velocity': float, 'breach_tick': int, 'end_tick': int,
                  'safe_tick': int}


def _topic(rig: str, name: str) -> str:
    return f'{rig.rstrip("/")}/{name}' if rig else f'/{name}'


def _stamp(ns: int):
    T = _TYPES.types['builtin_interfaces/msg/Time']
    return T(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def ros_distro() -> str:
    """Return the distribution a bag records: ``$ROS_DISTRO``, else ``'jazzy'``."""
    return os.environ.get('ROS_DISTRO') or DEFAULT_ROS_DISTRO


def _duration(name: str, t: QosTime) -> list[str]:
    return [f'  {name}:', f'    sec: {t.sec}', f'    nsec: {t.nsec}']


def qos_yaml(profiles: Sequence[Qos]) -> str:
    """
    Render offered QoS profiles as the text rosbag2 stores in an mcap channel's metadata.

    rosbag2 (metadata version 9) encodes each profile as a map in the order history, depth,
    reliability, durability, deadline, lifespan, liveliness, liveliness_lease_duration,
    avoid_ros_namespace_conventions, the policies by their rmw names (``keep_last``,
    ``transient_local``, ``unknown``...), and dumps the sequence with yaml-cpp's block style,
    without a final newline; an empty sequence is ``[]``.

    Examples
    --------
    >>> qos_yaml([])
    '[]'

    """
    lines: list[str] = []
    for q in profiles:
        lines += [f'- history: {q.history.name.lower()}', f'  depth: {q.depth}',
                  f'  reliability: {q.reliability.name.lower()}',
                  f'  durability: {q.durability.name.lower()}']
        lines += _duration('deadline', q.deadline) + _duration('lifespan', q.lifespan)
        lines += [f'  liveliness: {q.liveliness.name.lower()}']
        lines += _duration('liveliness_lease_duration', q.liveliness_lease_duration)
        lines += ['  avoid_ros_namespace_conventions: '
                  f'{"true" if q.avoid_ros_namespace_conventions else "false"}']
    return '\n'.join(lines) if lines else '[]'


class _McapStorage(McapWriter):
    """rosbags' mcap storage with the channel metadata of rosbag2's mcap plugin."""

    # Private (rosbags 0.11.9): the storage's channels, channel_stats, chunk and schemas.
    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        # ``offered_qos_profiles`` is rosbags' own rendering; rosbag2's is written instead.
        meta = BytesIO()
        for key, value in (('offered_qos_profiles',
                            qos_yaml(connection.ext.offered_qos_profiles)),
                           ('topic_type_hash', connection.digest)):
            write_string(meta, key)
            write_string(meta, value)
        self.channels.append(Channel(connection.id, connection.msgtype, connection.topic,
                                     connection.ext.serialization_format, meta.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)


_DISTRO_LINE = re.compile(r'^(\s*ros_distro: )rosbags$', re.MULTILINE)


class _Writer(Writer):
    """rosbags' writer recording ``ros_distro`` (it writes ``rosbags``) and rosbag2's channels."""

    # Private (rosbags 0.11.9): STORAGE_PLUGINS, storage, metapath and storage.close's text.
    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _McapStorage}

    def __init__(self, path: str, distro: str, **kwargs) -> None:
        super().__init__(path, **kwargs)
        plain = re.fullmatch(r'[A-Za-z][A-Za-z0-9_.-]*', distro)
        self._distro = distro if plain else json.dumps(distro)

    def _fix(self, text: str) -> str:
        return _DISTRO_LINE.sub(lambda m: m.group(1) + self._distro, text, count=1)

    def close(self) -> None:
        storage = self.storage
        close = storage.close
        # The storage keeps a copy of metadata.yaml (the mcap metadata record, sqlite's table).
        storage.close = lambda version, text: close(version, self._fix(text))
        super().close()
        tmp = self.metapath.with_suffix('.yaml.tmp')
        tmp.write_text(self._fix(self.metapath.read_text('utf8')), 'utf8')
        tmp.replace(self.metapath)


def _merged_metadata(files: list[dict], storage: str, custom: dict[str, str]) -> dict:
    """
    Return the ``rosbag2_bagfile_information`` of a bag made of closed ``files``.

    ``files`` are the metadata of each file as its writer wrote it (one file each); the topics'
    message counts are summed, the times spanned, ``relative_file_paths`` and ``files`` list
    them in order.  Every other key is the last file's (the writer's own choice of fields).
    """
    doc = dict(files[-1]) if files else {
        'version': 9, 'storage_identifier': storage, 'compression_format': '',
        'compression_mode': '', 'custom_data': custom or None, 'ros_distro': ros_distro()}
    topics: dict[tuple, dict] = {}
    for info in files:
        for t in info['topics_with_message_count']:
            meta = t['topic_metadata']
            key = (meta['name'], meta['type'])
            if key in topics:
                topics[key]['message_count'] += t['message_count']
            else:
                topics[key] = {'topic_metadata': meta, 'message_count': t['message_count']}
    entries = [f for info in files for f in info['files']]
    spans = [(f['starting_time']['nanoseconds_since_epoch'], f['duration']['nanoseconds'])
             for f in entries if f['message_count']]
    start = min((s for s, _ in spans), default=0)
    end = max((s + d for s, d in spans), default=0)
    doc.update({
        'relative_file_paths': [f['path'] for f in entries],
        'files': entries,
        'message_count': sum(info['message_count'] for info in files),
        'topics_with_message_count': list(topics.values()),
        'starting_time': {'nanoseconds_since_epoch': start},
        'duration': {'nanoseconds': end - start},
    })
    return doc


class BagWriter:
    """
    A split rosbag2 being recorded: open on construction, closed by :meth:`close` or ``with``.

    Parameters
    ----------
    path : path-like
        Bag directory to create (must not exist).
    storage : str
        ``'mcap'`` (default) or ``'sqlite3'``.
    custom_data : dict, optional
        String pairs stored in ``metadata.yaml`` (objective, mode, seed...).
    distro : str, optional
        ``ros_distro`` of the bag; default :func:`ros_distro`.

    Raises
    ------
    ValueError
        For an unknown storage.
    rosbags.rosbag2.WriterError
        When ``path`` exists.

    """

    def __init__(self, path: str | os.PathLike, storage: str = 'mcap',
                 custom_data: dict | None = None, distro: str | None = None) -> None:
        if storage not in STORAGES:
            raise ValueError(f'storage: must be one of {", ".join(STORAGES)}, got {storage!r}')
        self.path = os.fspath(path).rstrip(os.sep) or os.sep
        self._plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self._storage = storage
        self._custom = {str(k): str(v) for k, v in (custom_data or {}).items()}
        try:
            os.makedirs(self.path)
        except FileExistsError:
            raise WriterError(f'{self.path} exists already, not overwriting.') from None
        self._writer: Writer | None = None
        self._files: list[dict] = []  # the closed files' metadata.yaml, in order
        self._distro = distro or ros_distro()
        self._conns: dict[str, object] = {}
        self._lock = threading.Lock()
        self.closed = False
        self.counts: dict[str, int] = {}
        self._write_metadata()

    @property
    def files(self) -> list[str]:
        """Return the closed files of the bag (names relative to :attr:`path`), in order."""
        return [f['relative_file_paths'][0] for f in self._files]

    def _open_file(self) -> Writer:
        name = f'{os.path.basename(self.path)}_{len(self._files)}'
        writer = _Writer(os.path.join(self.path, name), self._distro, version=9,
                         storage_plugin=self._plugin)
        for key, value in self._custom.items():
            writer.set_custom_data(key, value)
        writer.open()
        self._conns = {}
        return writer

    def _close_file(self) -> None:
        """Close the file being written, move it into the bag and list it in metadata.yaml."""
        writer, self._writer = self._writer, None
        writer.close()
        part = os.fspath(writer.path)
        with open(os.path.join(part, 'metadata.yaml'), encoding='utf-8') as fh:
            info = yaml.safe_load(fh)['rosbag2_bagfile_information']
        name = info['relative_file_paths'][0]
        with open(os.path.join(part, name), 'rb') as fh:
            os.fsync(fh.fileno())
        os.replace(os.path.join(part, name), os.path.join(self.path, name))
        shutil.rmtree(part)
        self._files.append(info)
        self._write_metadata()

    def _write_metadata(self) -> None:
        """Write ``metadata.yaml`` of the closed files atomically (and durably)."""
        doc = _merged_metadata(self._files, self._storage, self._custom)
        meta = os.path.join(self.path, 'metadata.yaml')
        tmp = meta + '.tmp'
        with open(tmp, 'w', encoding='utf-8') as fh:
            yaml.safe_dump({'rosbag2_bagfile_information': doc}, fh, sort_keys=False)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, meta)
        fd = os.open(self.path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def split(self) -> None:
        """
        Close the file being written (when it holds messages); the next message starts another.

        After it returns, everything written so far is in closed files listed in
        ``metadata.yaml``: readable whatever happens to the process next.
        """
        with self._lock:
            if self.closed:
                raise RuntimeError(f'bag {self.path} is closed')
            if self._writer is not None:
                self._close_file()

    def _connection(self, topic: str, msgtype: str, offered: Sequence[Qos]):
        if self._writer is None:
            self._writer = self._open_file()
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=_TYPES,
                                               offered_qos_profiles=list(offered))
            self._conns[topic] = conn
            self.counts.setdefault(topic, 0)
        return conn

    def _write(self, topic: str, msgtype: str, stamp_ns: int, data: bytes,
               offered: Sequence[Qos] = ()) -> None:
        conn = self._connection(topic, msgtype, offered)
        self._writer.write(conn, int(stamp_ns), data)
        self.counts[topic] += 1

    def write_recording(self, rec: Recording,
                        offered: Mapping[str, Sequence[Qos]] | None = None) -> None:
        """
        Write one evaluation's messages (raw bytes as received when the recording has them).

        Parameters
        ----------
        rec : Recording
            The evaluation's messages.
        offered : mapping, optional
            Rig topic (``'motor/velocity'``...) -> the QoS profiles its publishers offered, as
            read from the graph; recorded with the topic when the bag first writes it (a topic
            left out gets none, ``[]``, as rosbag2 writes for a topic nobody published).

        """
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
                self._write(_topic(rec.rig, name), msgtype, s, data,
                            (offered or {}).get(name, ()))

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
        """Close the last file and write metadata.yaml; safe to call twice, from a signal path."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            if self._writer is None and not self._files:
                self._writer = self._open_file()  # an empty bag still has one (empty) file
            if self._writer is not None:
                self._close_file()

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


def _evaluations(bag: BagPieces) -> list[Evaluation]:
    def parse(msgs: list) -> list[Evaluation]:
        return [_parse_evaluation(_TYPES.deserialize_cdr(data, _STATUS))
                for _, _, _, data in msgs]

    return bag.read({EVALUATION_TOPIC}, parse=parse)


def read_evaluations(path: str | os.PathLike, warn: Warn | None = None) -> list[Evaluation]:
    """
    Read every ``/ga_tuner/evaluation`` record of a bag, in the order written.

    The bag is read piece by piece (:class:`~dcmotor_ros.hil.bagpieces.BagPieces`): the records
    of a piece that cannot be read are left out, ``warn`` called with a line naming it (default:
    a :class:`~dcmotor_ros.hil.errors.BagWarning`).

    Raises
    ------
    BagError
        Naming the bag and each file's reason when ``metadata.yaml`` or every piece is
        unreadable.

    """
    return _evaluations(BagPieces(path, warn))


def bag_topics(path: str | os.PathLike, warn: Warn | None = None) -> dict[str, tuple[str, int]]:
    """
    Return ``topic -> (message type, message count)`` of the readable pieces of a bag.

    A piece that cannot be read is skipped and counts nothing (``warn`` as
    :func:`read_evaluations`); :class:`BagError` when none can be read.
    """
    return BagPieces(path, warn).counts()


def _window(bag: BagPieces, ev: Evaluation) -> Recording:
    want = {_topic(ev.rig, n): n for n in RIG_TOPICS}
    series: dict[str, list] = {n: [] for n in RIG_TOPICS}
    msgs = bag.read(want, ev.start_ns, ev.end_ns + 1, check=False)
    if not msgs:
        raise ValueError(f'no messages of rig {ev.rig!r} from {ev.start_ns} to {ev.end_ns} ns '
                         f'in {bag.path}')
    for topic, msgtype, stamp, data in msgs:
        series[want[topic]].append((stamp, _TYPES.deserialize_cdr(data, msgtype)))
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


def _recording(bag: BagPieces, ev: Evaluation) -> Recording:
    try:
        return _window(bag, ev)
    except ValueError as exc:
        lost = bag.skipped_in(ev.start_ns, ev.end_ns)
        if not lost or isinstance(exc, BagError):
            raise
        raise BagError(f'{bag.path}: the recording of evaluation {ev.generation}.'
                       f'{ev.individual} may lie in a piece that cannot be read: ' + '; '.join(
                           f'{f} ({why})' for f, why in lost.items())) from None


def read_recording(path: str | os.PathLike, ev: Evaluation,
                   warn: Warn | None = None) -> Recording:
    """
    Read the recording of one evaluation back from a bag.

    The messages of the evaluation's rig stamped between ``ev.start_ns`` and ``ev.end_ns`` are
    collected per topic from every readable piece (``warn`` as :func:`read_evaluations`); the
    setpoint of each tick is the last setpoint message at or before it.

    Raises
    ------
    ValueError
        When the topics of the window do not hold one message per tick each.
    BagError
        When the window may lie in a piece that cannot be read (naming it), or no piece can.

    """
    return _recording(BagPieces(path, warn), ev)


def read_custom_data(path: str | os.PathLike) -> dict[str, str]:
    """
    Return the custom data pairs of a bag's ``metadata.yaml`` (empty when it has none).

    Raises
    ------
    BagError
        Naming ``metadata.yaml`` when it is missing or cannot be read.

    """
    return BagPieces(path).custom_data()


def step_test(rec: Recording, gains: Iterable[float], controller: cfg.ControllerParams,
              name: str) -> StepTest:
    """
    Turn a recording into the core's :class:`~dcmotor_ros.core.identify.StepTest`.

    The scenario is read from the recording: the setpoint must be 0 then one constant value
    (a step at the first tick, or later); the load is 0 (the HIL rigs have none).

    Raises
    ------
    IdentificationError
        Naming the recording when it is not a single step or not sampled at the controller's
        rate.

    """
    stamps = np.asarray(rec.stamps, dtype=np.int64)
    if stamps.size < 2:
        raise IdentificationError(f'{name}: {stamps.size} ticks recorded')
    period = np.diff(stamps)
    want = int(round(controller.dt * 1e9))
    if np.any(np.abs(period - want) > 1):
        raise IdentificationError(f'{name}: ticks {int(period.min())}..{int(period.max())} ns '
                                  f'apart, the controller runs at {controller.rate_hz:g} Hz')
    sp = np.asarray(rec.setpoint, dtype=float)
    final = float(sp[-1])
    on = np.flatnonzero(sp != final)
    k0 = int(on[-1]) + 1 if on.size else 0
    if final == 0.0 or np.any(sp[:k0] != 0.0):
        raise IdentificationError(f'{name}: the setpoint is not one step from 0 (values '
                                  f'{sorted(set(sp.tolist()))[:4]})')
    scenario = Scenario(setpoint=final, horizon=(stamps.size - 1) * controller.dt,
                        setpoint_time=k0 * controller.dt)
    return StepTest(rec.velocity, rec.current, rec.voltage, tuple(gains), controller, scenario,
                    name)


def read_step_tests(path: str | os.PathLike, controller: cfg.ControllerParams | None = None,
                    warn: Warn | None = None) -> tuple[list[StepTest], list[str]]:
    """
    Read every valid evaluation of a tuner's bag as a step test to identify from.

    Parameters
    ----------
    path : path-like
        The bag directory.
    controller : ControllerParams, optional
        The controller to assume when the bag does not record its own (bags written before
        the ``controller`` custom data); default: ``ControllerParams()``.
    warn : callable, optional
        Called with one line per piece of the bag that cannot be read (naming the file and
        why); the evaluations of the other pieces are read.  Default: a
        :class:`~dcmotor_ros.hil.errors.BagWarning`.

    Returns
    -------
    tests : list of StepTest
        One per valid evaluation, in the order recorded, named ``BAG#generation.individual``.
    notes : list of str
        What was assumed or left out (rejected or failed evaluations, a missing controller, an
        evaluation whose recording is in a piece that cannot be read).

    Raises
    ------
    IdentificationError
        Naming the bag (and the evaluation, or each piece's reason) when it cannot be read or a
        recording is unfit.

    """
    path = os.fspath(path)
    try:
        pieces = BagPieces(path, warn)
        custom = pieces.custom_data()
    except BagError as exc:
        raise IdentificationError(str(exc)) from None
    notes = []
    if CONTROLLER_KEY in custom:
        try:
            values = json.loads(custom[CONTROLLER_KEY])
            ctrl = cfg.from_mapping(cfg.ControllerParams, values, f'{path} metadata')
        except (ValueError, ConfigError) as exc:
            raise IdentificationError(f'{path}: unreadable controller custom data: {exc}'
                                      ) from None
    else:
        ctrl = controller if controller is not None else cfg.ControllerParams()
        notes.append(f'{path}: no controller parameters in the bag; assumed ' + (
            'the given ones' if controller is not None else 'the defaults (ControllerParams())'))
    try:
        evs = _evaluations(pieces)
    except BagError as exc:
        raise IdentificationError(str(exc)) from None
    tests = []
    left = [ev for ev in evs if not ev.valid]
    if left:
        notes.append(f'{path}: {len(left)} evaluation(s) not valid (rejected or failed), left '
                     'out')
    for ev in evs:
        if not ev.valid:
            continue
        name = f'{os.path.basename(path.rstrip(os.sep))}#{ev.generation}.{ev.individual}'
        try:
            rec = _recording(pieces, ev)
        except BagError as exc:
            notes.append(f'{name} left out: {exc}')
            continue
        except ValueError as exc:
            raise IdentificationError(f'{path}: evaluation {ev.generation}.{ev.individual}: '
                                      f'{exc}') from None
        tests.append(step_test(rec, ev.gains, ctrl, name))
    if not tests:
        raise IdentificationError(f'{path}: no valid evaluation recorded' + (
            ' in the pieces that can be read' if pieces.skipped else ''))
    return tests, notes


def controller_custom_data(controller: cfg.ControllerParams) -> dict[str, str]:
    """Return the custom data pair that records ``controller`` in a bag's metadata.yaml."""
    return {CONTROLLER_KEY: json.dumps(dataclasses.asdict(controller), sort_keys=True)}
