# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Record one rig's measurements and commands tick by tick, like ``ros2 bag record`` does.

The recorder takes the serialized messages of ``motor/velocity``, ``motor/current``,
``motor/joint_states``, ``motor/voltage_command`` and ``controller/setpoint`` in a thread of
its own, outside any executor (a callback per message would be the bottleneck at several
thousand ticks per second), and writes them into the bag verbatim.  Samples are assigned to
ticks by the joint states' simulation time and the DDS publication sequence numbers, never by
arrival order (:class:`Recorder` says how).  A lost sample, a gap, a restarted publisher or a
wrong tick count makes the recording unfit (:meth:`Recorder.ticks_since_arm` and
:func:`~dcmotor_ros.hil.records.check_recording` say why), and the runner
retries.  While a :class:`~dcmotor_ros.hil.safety.Supervisor` is attached every velocity and
current sample is checked as it is taken.  The live protocol: docs/ga_tuner.md.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Iterable

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from dcmotor_ros.core.errors import DcMotorError
from dcmotor_ros.ros.polled import take_samples
from dcmotor_ros.ros.qos import matching_qos

from .settings import rig_topic

__all__ = ['Recorder', 'Ticks', 'float64_values', 'header_stamps', 'offered_qos', 'RecordingError',
           'Incomplete']

_TYPES = get_typestore(Stores.ROS2_JAZZY)
_CDR_LE = b'\x00\x01\x00\x00'
TOPICS = {'motor/velocity': Float64, 'motor/current': Float64,
          'motor/joint_states': JointState, 'motor/voltage_command': Float64,
          'controller/setpoint': Float64}
_SIM_TOPICS = ('motor/velocity', 'motor/current', 'motor/joint_states')


class RecordingError(DcMotorError, RuntimeError):
    """The recording of a window is unfit; the message says why."""


class Incomplete(RecordingError):
    """
    Samples of the window are missing *so far*.

    A reliable reader gets a sample the transport dropped (a receive queue overflowing while
    the process was not scheduled) when the writer repairs it, after its next heartbeat
    (every 50 ms with the package's Fast DDS profile, every 3 s with Fast DDS's own default).
    Worth waiting for, unlike the other defects.
    """


def _time(d: Duration) -> QosTime:
    sec, nsec = divmod(int(d.nanoseconds), 1_000_000_000)
    return QosTime(sec=sec, nsec=nsec)


def offered_qos(infos: Iterable) -> list[Qos]:
    """
    Return the QoS profiles publishers offer, as the graph reports them.

    ``infos`` are the ``TopicEndpointInfo`` of :meth:`Node.get_publishers_info_by_topic`; the
    profiles come in the form a bag records them (``rosbags``), one per publisher, in order.
    The graph carries the policies that matter for matching; history and depth are not sent in
    discovery, so they read ``UNKNOWN`` and 0 (as in any ``ros2 bag record`` bag).
    """
    out = []
    for info in infos:
        q = info.qos_profile
        out.append(Qos(history=QosHistory(int(q.history)), depth=int(q.depth),
                       reliability=QosReliability(int(q.reliability)),
                       durability=QosDurability(int(q.durability)),
                       deadline=_time(q.deadline), lifespan=_time(q.lifespan),
                       liveliness=QosLiveliness(int(q.liveliness)),
                       liveliness_lease_duration=_time(q.liveliness_lease_duration),
                       avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions)))
    return out


def float64_values(raws: list[bytes]) -> np.ndarray:
    """
    Decode serialized std_msgs/Float64 messages, shape (N,).

    Little-endian CDR with the fixed 12-byte layout (encapsulation header + one double) is read
    in one numpy call; anything else goes through the ``rosbags`` deserializer.
    """
    if raws and all(len(r) == 12 and r[:4] == _CDR_LE for r in raws):
        return np.frombuffer(b''.join(r[4:] for r in raws), dtype='<f8').copy()
    return np.array([_TYPES.deserialize_cdr(r, 'std_msgs/msg/Float64').data for r in raws],
                    dtype=float)


def header_stamps(raws: list[bytes]) -> np.ndarray:
    """
    Decode the header stamps of serialized messages that start with a std_msgs/Header, in ns.

    The stamp is the first field of the message (int32 sec, uint32 nanosec right after the
    encapsulation header); big-endian messages go through ``rosbags``.
    """
    out = np.empty(len(raws), dtype=np.int64)
    for k, r in enumerate(raws):
        if r[:4] == _CDR_LE:
            sec = int.from_bytes(r[4:8], 'little', signed=True)
            nsec = int.from_bytes(r[8:12], 'little', signed=False)
        else:
            h = _TYPES.deserialize_cdr(r, 'sensor_msgs/msg/JointState').header.stamp
            sec, nsec = h.sec, h.nanosec
        out[k] = sec * 1_000_000_000 + nsec
    return out


class _Stream:
    """Messages of one topic as taken: sequence number, source timestamp, serialized bytes."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.seq: list[int] = []
        self.src: list[int] = []
        self.raw: list[bytes] = []
        self.restarts = 0

    def add(self, raw: bytes, info: dict) -> None:
        seq = int(info.get('publication_sequence_number') or 0)
        with self.lock:
            if self.seq and seq <= self.seq[-1]:
                self.restarts += 1
            self.seq.append(seq)
            self.src.append(int(info['source_timestamp']))
            self.raw.append(raw)

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, list[bytes]]:
        """Return (sequence numbers, source times, serialized messages) taken so far."""
        with self.lock:
            return (np.asarray(self.seq, dtype=np.int64), np.asarray(self.src, dtype=np.int64),
                    list(self.raw))

    def clear(self) -> None:
        with self.lock:
            self.seq.clear()
            self.src.clear()
            self.raw.clear()
            self.restarts = 0

    def tail(self, start: int) -> list[bytes]:
        """Return the serialized messages from position ``start`` on."""
        with self.lock:
            return self.raw[start:]

    def __len__(self) -> int:
        return len(self.raw)


class Recorder:
    """
    Take one rig's messages in a background thread while armed.

    Samples are assigned to ticks without trusting arrival order: ``motor/joint_states``
    carries its tick's simulation time; velocity, current and joint states come from one
    simulator process once per tick, so their publication sequence numbers differ by a constant
    within its lifetime (found once from the source timestamps, checked on every tick); the
    command answering tick k is the first published after tick k's joint state and before tick
    k + 1's, which fixes the controller's offset once per controller lifetime; and
    ``controller/setpoint`` has the sequence numbers of the commands, so each command's setpoint
    is known exactly.  Source timestamps are compared only between a rig's two nodes, so those
    must share a clock (one machine); the tuner may run elsewhere.

    Parameters
    ----------
    node : rclpy.node.Node
        A node that no executor spins (the recorder takes its messages itself).
    rig : str
        The rig namespace.
    depth : int
        History depth of each subscription (messages buffered while the thread is behind).

    """

    def __init__(self, node: Node, rig: str, depth: int = 20000) -> None:
        self.rig = rig
        self.node = node
        self._depth = depth
        self._subs: dict[str, Any] = {}
        #: Topic -> the QoS profiles its publishers offered when the recorder subscribed.
        self.offered: dict[str, list[Qos]] = {}
        self._streams = {name: _Stream() for name in TOPICS}
        self._lock = threading.Lock()
        self._armed = False
        self._running = True
        self._last_js = 0
        self.supervisor: Any = None
        self._thread = threading.Thread(target=self._loop, name=f'recorder{rig}', daemon=True)

    def topic(self, name: str) -> str:
        """Return the fully qualified name of a rig topic."""
        return rig_topic(self.rig, name)

    def ensure_subscriptions(self) -> list[str]:
        """Subscribe to the topics whose publishers are visible; return those still missing."""
        missing = []
        for name, msg_type in TOPICS.items():
            if name in self._subs:
                continue
            infos = self.node.get_publishers_info_by_topic(self.topic(name))
            if not infos:
                missing.append(self.topic(name))
                continue
            self.offered[name] = offered_qos(infos)
            qos = matching_qos(infos, self._depth)
            with self._lock:
                self._subs[name] = self.node.create_subscription(
                    msg_type, self.topic(name), lambda _: None, qos, raw=True)
        if not self._thread.is_alive() and not missing:
            self._thread.start()
        return missing

    def matched(self) -> bool:
        """Whether every subscription has a matched publisher."""
        return len(self._subs) == len(TOPICS) and all(
            s.get_publisher_count() > 0 for s in self._subs.values())

    def _take_all(self) -> int:
        n = 0
        with self._lock:
            subs = list(self._subs.items())
        for name, sub in subs:
            stream = self._streams[name]
            samples = take_samples(sub)
            while True:
                try:
                    raw, info = next(samples)
                except StopIteration:
                    break
                except Exception:  # noqa: BLE001 - node destroyed under us at shutdown
                    return n
                n += 1
                if name == 'motor/joint_states':
                    self._last_js = time.monotonic()
                if self._armed:
                    stream.add(bytes(raw), info)
                    sup = self.supervisor
                    if sup is not None and name in ('motor/velocity', 'motor/current'):
                        sup.check(name, float64_values([stream.raw[-1]]), len(stream) - 1)
        return n

    def _loop(self) -> None:
        while self._running:
            if self._take_all() == 0:
                time.sleep(0.0002 if self._armed else 0.001)

    def arm(self) -> None:
        """Drop everything taken so far and start keeping messages."""
        self._take_all_discard()
        for s in self._streams.values():
            s.clear()
        self._armed = True

    def _take_all_discard(self) -> None:
        armed, self._armed = self._armed, False
        self._take_all()
        self._armed = armed

    def disarm(self) -> None:
        """Stop keeping messages."""
        self._armed = False

    def alive(self, within: float) -> bool:
        """Whether a joint state arrived within the last ``within`` seconds."""
        return time.monotonic() - self._last_js < within

    def arrived_since(self, t: float) -> bool:
        """Whether a joint state arrived after the monotonic time ``t``."""
        return self._last_js > t

    def count(self, topic: str) -> int:
        """Return the messages of ``topic`` kept since :meth:`arm`."""
        return len(self._streams[topic])

    def last_stamp(self) -> int | None:
        """Return the stamp of the newest joint state kept since :meth:`arm`, ns (or None)."""
        raw = self._streams['motor/joint_states'].tail(-1)
        return int(header_stamps(raw)[0]) if raw else None

    def commands(self, start: int = 0) -> np.ndarray:
        """Return the voltage commands kept since :meth:`arm`, from position ``start`` on."""
        return self.samples('motor/voltage_command', start)

    def samples(self, topic: str, start: int = 0) -> np.ndarray:
        """Return the values of a Float64 topic kept since :meth:`arm`, from ``start`` on."""
        return float64_values(self._streams[topic].tail(start))

    def applied_setpoints(self, start: int = 0) -> np.ndarray:
        """
        Return the setpoint each command from position ``start`` on was computed with, rad/s.

        Matched by publication sequence number (NaN where that setpoint was not taken yet).
        """
        seq, _, _ = self._streams['motor/voltage_command'].snapshot()
        sp_seq, _, sp_raw = self._streams['controller/setpoint'].snapshot()
        if sp_seq.size:
            rows = _rows(sp_seq, seq[start:])
        else:
            rows = np.full(max(seq.size - start, 0), -1)
        out = np.full(rows.size, np.nan)
        ok = rows >= 0
        if ok.any():
            out[ok] = float64_values([sp_raw[i] for i in rows[ok]])
        return out

    def stop(self) -> None:
        """End the thread and destroy the subscriptions (they would go on receiving)."""
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if self._thread.is_alive():
            return  # still in a take: its subscriptions end with the node
        with self._lock:
            subs, self._subs = self._subs, {}
        for sub in subs.values():
            self.node.destroy_subscription(sub)

    # -- assembling ticks --------------------------------------------------------------------

    def ticks_since_arm(self, lockstep: bool = True) -> 'Ticks':
        """
        Line up everything kept since :meth:`arm`, one row per simulator tick.

        In lockstep the controller answers every tick exactly once, and each tick's row holds
        the command answering it.  In real time the controller may skip ticks (it answers the
        newest one it has), so each tick's row holds the newest command published before the
        next tick was sampled: the command the simulator holds over the next period.

        Raises
        ------
        RecordingError
            When a publisher restarted while armed or nothing can be lined up.

        """
        snaps = {n: self._streams[n].snapshot() for n in TOPICS}
        for name in TOPICS:
            if self._streams[name].restarts:
                # Sequence numbers that go back: a publisher that restarted, or two of them.
                count = self.node.count_publishers(self.topic(name))
                raise RecordingError(
                    f'{self.topic(name)}: publisher restarted during the recording' if count < 2
                    else f'{self.topic(name)}: {count} publishers interleaved in the recording '
                    '(another rig of this namespace in the domain?)')
        js_seq, js_src, js_raw = snaps['motor/joint_states']
        if js_seq.size == 0:
            raise RecordingError(f'{self.topic("motor/joint_states")}: nothing recorded')
        ticks = Ticks(stamps=header_stamps(js_raw), seq=js_seq,
                      raw={'motor/joint_states': js_raw})
        # The simulator publishes a tick's current, velocity and joint state in this order, and
        # the next tick only after the command answering this one: so the command of tick k
        # comes after tick k's current and velocity (not necessarily after its joint state)
        # and before any sample of tick k + 1.
        lower = np.full(js_seq.size, np.iinfo(np.int64).min)
        upper = np.full(js_seq.size, np.iinfo(np.int64).max)
        upper[:-1] = js_src[1:]
        for name in ('motor/velocity', 'motor/current'):
            seq, src, raw = snaps[name]
            idx = self._sim_rows(seq, src, js_seq, js_src)
            ticks.index[name] = idx
            ticks.raw[name] = raw
            ok = idx >= 0
            t = src[np.maximum(idx, 0)] if src.size else np.zeros(js_seq.size, np.int64)
            lower = np.where(ok, np.maximum(lower, t), lower)
            upper[:-1] = np.where(ok[1:], np.minimum(upper[:-1], t[1:]), upper[:-1])
        seq, src, raw = snaps['motor/voltage_command']
        if lockstep:
            idx = self._command_rows(seq, src, js_seq, lower, upper)
        else:
            idx = np.searchsorted(src, upper, side='left') - 1
            idx[upper == np.iinfo(np.int64).max] = -1  # the last tick: not known yet
        ticks.index['motor/voltage_command'] = idx
        ticks.raw['motor/voltage_command'] = raw
        sp_seq, _, sp_raw = snaps['controller/setpoint']
        ticks.raw['controller/setpoint'] = sp_raw
        ticks.command_seq = seq
        ticks.setpoint_seq = sp_seq
        ticks.index['controller/setpoint'] = np.where(
            idx >= 0, _rows(sp_seq, seq[np.maximum(idx, 0)]) if seq.size and sp_seq.size
            else -1, -1)
        ticks.lower, ticks.command_src = lower, src
        t = src[np.maximum(idx, 0)] if src.size else np.zeros(js_seq.size, np.int64)
        ticks.in_step = (idx >= 0) & (t > lower) & (t < upper)
        return ticks

    @staticmethod
    def _sim_rows(seq: np.ndarray, src: np.ndarray, js_seq: np.ndarray,
                  js_src: np.ndarray) -> np.ndarray:
        """Row of each tick in a simulator topic's stream (-1: not received)."""
        if seq.size == 0:
            return np.full(js_seq.size, -1)
        # Tick k's sample is the last one published before tick k's joint state; the sequence
        # offset is the most common one over the ticks (robust to a lost sample).
        j = np.searchsorted(src, js_src, side='left') - 1
        ok = j >= 0
        if not ok.any():
            return np.full(js_seq.size, -1)
        offsets, counts = np.unique(seq[j[ok]] - js_seq[ok], return_counts=True)
        return _rows(seq, js_seq + int(offsets[np.argmax(counts)]))

    @staticmethod
    def _command_rows(seq: np.ndarray, src: np.ndarray, js_seq: np.ndarray, lower: np.ndarray,
                      upper: np.ndarray) -> np.ndarray:
        """Row of the command answering each tick (-1: none)."""
        if seq.size == 0:
            return np.full(js_seq.size, -1)
        # The answer to tick k is published after tick k's samples and before tick k + 1's;
        # the offset between the two sequences is the most common one over all ticks.
        j = np.searchsorted(src, lower, side='right')
        ok = (j < seq.size)
        ok[ok] &= src[j[ok]] < upper[ok]
        if not ok.any():
            return np.full(js_seq.size, -1)
        offsets, counts = np.unique(seq[j[ok]] - js_seq[ok], return_counts=True)
        return _rows(seq, js_seq + int(offsets[np.argmax(counts)]))


def _rows(seq: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Positions of the sequence numbers ``want`` in the sorted ``seq`` (-1 where absent)."""
    pos = np.searchsorted(seq, want)
    pos_c = np.minimum(pos, seq.size - 1)
    return np.where((pos < seq.size) & (seq[pos_c] == want), pos_c, -1)


class Ticks:
    """
    Ticks recorded since the recorder was armed, lined up.

    Attributes
    ----------
    stamps : ndarray of int64, shape (K,)
        Simulation time of each tick, ns (from its joint state).
    seq : ndarray of int64, shape (K,)
        Publication sequence number of each tick's joint state.
    index : dict
        Topic -> row of each tick's message in ``raw[topic]`` (-1: lost or not answered).
    in_step : ndarray of bool, shape (K,)
        Whether the command of each tick was published between that tick's samples and the
        next tick's (always so in lockstep, unless a command not answering a tick slipped in,
        e.g. a controller watchdog's 0 V).
    raw : dict
        Topic -> serialized messages as taken.

    """

    def __init__(self, stamps: np.ndarray, seq: np.ndarray, raw: dict) -> None:
        self.stamps = stamps
        self.seq = seq
        self.raw = raw
        self.index: dict[str, np.ndarray] = {}
        self.in_step = np.zeros(stamps.size, dtype=bool)
        self.lower = np.zeros(stamps.size, dtype=np.int64)
        self.command_src = np.zeros(0, dtype=np.int64)
        self.command_seq = np.zeros(0, dtype=np.int64)
        self.setpoint_seq = np.zeros(0, dtype=np.int64)

    def __len__(self) -> int:
        return int(self.stamps.size)

    def tick_of_command(self, row: int) -> int:
        """Return the newest tick whose samples were published before command ``row``."""
        # A tick whose samples are missing (not taken yet, or lost) has no bound of its own:
        # it takes its successor's, which keeps the bounds sorted and never claims a command
        # for it (the command answering it maps to the tick before, whose window then takes
        # in the missing samples and waits for them).
        missing = self.lower == np.iinfo(np.int64).min
        lower = np.where(missing, np.iinfo(np.int64).max, self.lower)
        lower = np.minimum.accumulate(lower[::-1])[::-1]
        return int(np.searchsorted(lower, self.command_src[row], side='left')) - 1

    def values(self, topic: str, rows: slice = slice(None)) -> np.ndarray:
        """Float64 values of ``topic`` for the ticks ``rows`` (NaN where missing)."""
        idx = self.index[topic][rows]
        out = np.full(idx.size, np.nan)
        ok = idx >= 0
        if ok.any():
            out[ok] = float64_values([self.raw[topic][i] for i in idx[ok]])
        return out

    def window(self, k0: int, samples: int, period_ns: int, lockstep: bool = True) -> dict:
        """
        Cut ``samples`` ticks from row ``k0``, checking that nothing is missing.

        With ``lockstep``, every command must also be in step with its tick (:attr:`in_step`).

        Returns
        -------
        dict
            ``stamps``, ``velocity``, ``current``, ``voltage`` (samples,) and ``raw``
            (topic -> serialized messages of the window, in tick order).

        Raises
        ------
        RecordingError
            Naming the first defect: too few ticks, a gap in simulation time, a lost sample,
            an unanswered tick.

        """
        if k0 < 0 or len(self) - k0 < samples:
            raise Incomplete(f'{max(len(self) - k0, 0)} of {samples} ticks recorded')
        sl = slice(k0, k0 + samples)
        d = np.diff(self.stamps[sl])
        if d.size and (d.min() <= 0 or d.max() > 1.5 * period_ns):
            k = int(np.argmax(np.abs(d - period_ns)))
            raise RecordingError(f'simulation time jumps by {d[k] / period_ns:.3g} periods after '
                                 f'tick {k} of the window')
        if np.any(np.diff(self.seq[sl]) != 1):
            raise Incomplete('motor/joint_states: lost samples')
        out = {'stamps': self.stamps[sl].copy(),
               'raw': {'motor/joint_states': self.raw['motor/joint_states'][sl]}}
        for topic in ('motor/velocity', 'motor/current', 'motor/voltage_command'):
            idx = self.index[topic][sl]
            if np.any(idx < 0):
                what = 'unanswered ticks' if topic.endswith('command') else 'lost samples'
                raise Incomplete(f'{topic}: {int(np.sum(idx < 0))} {what} in the window')
            if lockstep and topic.endswith('command') and not self.in_step[sl].all():
                k = int(np.argmin(self.in_step[sl]))
                raise RecordingError(f'{topic}: out of step with the ticks from tick {k} of the '
                                     'window (a command that answers no tick: a controller '
                                     'watchdog?)')
            if topic.endswith('command') and np.any(self.index['controller/setpoint'][sl] < 0):
                # Published after each command: not taken yet (or lost, then repaired).
                raise Incomplete('controller/setpoint: '
                                 f'{int(np.sum(self.index["controller/setpoint"][sl] < 0))} '
                                 'setpoints of the window not lined up yet')
            raws = [self.raw[topic][i] for i in idx]
            out['raw'][topic] = raws
            out[{'motor/velocity': 'velocity', 'motor/current': 'current',
                 'motor/voltage_command': 'voltage'}[topic]] = float64_values(raws)
        return out
