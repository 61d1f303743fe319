# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""Lining recorded messages up into ticks, with messages missing, late or out of step."""

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from dcmotor_ros.hil.recorder import Incomplete, Recorder, RecordingError

PERIOD = 1_000_000  # ns
TICKS = 64
# Each topic's first sequence number: the writers published before the recorder was armed.
FIRST_SEQ = {'motor/current': 11, 'motor/velocity': 12, 'motor/joint_states': 13,
             'motor/voltage_command': 40, 'controller/setpoint': 40}


def _feed(drop=(), late=(), setpoints=True):
    """
    Fill a recorder's streams as a lockstep rig would, tick by tick.

    Tick k publishes current, velocity, joint state (simulation time k periods), then the
    controller answers with the command k / 10 and the setpoint 0 it used (unless not
    ``setpoints``).  ``drop`` lists (topic, tick) never taken; ``late`` lists (topic, tick)
    that are taken only by :func:`_repair`.
    """
    rec = Recorder(node=None, rig='/rig0')
    held = []
    t = 1_000_000_000
    for k in range(TICKS):
        joint = JointState(name=['motor'], position=[0.0], velocity=[float(k)], effort=[0.0])
        joint.header.stamp.sec, joint.header.stamp.nanosec = divmod(k * PERIOD, 10**9)
        msgs = (('motor/current', Float64(data=-float(k))),
                ('motor/velocity', Float64(data=float(k))),
                ('motor/joint_states', joint),
                ('motor/voltage_command', Float64(data=k / 10)),
                ('controller/setpoint', Float64(data=0.0)))
        for name, msg in msgs[:None if setpoints else -1]:
            t += 10_000
            info = {'publication_sequence_number': FIRST_SEQ[name] + k, 'source_timestamp': t}
            item = (name, serialize_message(msg), info)
            if (name, k) in drop:
                continue
            if (name, k) in late:
                held.append(item)
                continue
            rec._streams[name].add(item[1], item[2])
    return rec, held


def _repair(rec, held):
    """Deliver the held messages in sequence order, as a reliable reader does after a repair."""
    for name in {h[0] for h in held}:
        stream = rec._streams[name]
        items = list(zip(stream.seq, stream.src, stream.raw))
        items += [(h[2]['publication_sequence_number'], h[2]['source_timestamp'], h[1])
                  for h in held if h[0] == name]
        stream.clear()
        for seq, src, raw in sorted(items):
            stream.add(raw, {'publication_sequence_number': seq, 'source_timestamp': src})


def test_complete_recording_lines_up_every_tick():
    ticks = _feed()[0].ticks_since_arm()
    k = np.arange(TICKS)
    assert len(ticks) == TICKS
    np.testing.assert_array_equal(ticks.stamps, k * PERIOD)
    np.testing.assert_array_equal(ticks.values('motor/velocity'), k)
    np.testing.assert_array_equal(ticks.values('motor/current'), -k)
    np.testing.assert_array_equal(ticks.values('motor/voltage_command'), k / 10)
    assert ticks.in_step.all()
    assert [ticks.tick_of_command(j) for j in range(TICKS)] == list(range(TICKS))
    win = ticks.window(5, 20, PERIOD)
    np.testing.assert_array_equal(win['voltage'], np.arange(5, 25) / 10)


@pytest.mark.parametrize('hole', [30, 31, 32, 33])
def test_missing_samples_do_not_move_the_commands_ticks(hole):
    # Velocity and current of one tick lost: that tick has no bound of its own.  The commands
    # must still map to their own ticks, wherever the hole sits in the binary search.
    rec, _ = _feed(drop={('motor/velocity', hole), ('motor/current', hole)})
    ticks = rec.ticks_since_arm()
    assert np.isnan(ticks.values('motor/velocity')[hole])
    for j in range(TICKS):
        if j != hole:
            assert ticks.tick_of_command(j) == j, j
    win = ticks.window(hole + 1, 20, PERIOD)  # the ticks after the hole are whole
    np.testing.assert_array_equal(win['velocity'], np.arange(hole + 1, hole + 21))
    np.testing.assert_array_equal(win['voltage'], np.arange(hole + 1, hole + 21) / 10)
    with pytest.raises(Incomplete, match='motor/velocity: 1 lost samples in the window'):
        ticks.window(hole - 5, 20, PERIOD)


def test_samples_awaiting_repair_complete_the_window_once_delivered():
    # A reliable reader holds everything after a dropped sample until the writer repairs it.
    late = {('motor/velocity', k) for k in range(20, TICKS)}
    rec, held = _feed(late=late)
    with pytest.raises(Incomplete, match='motor/velocity: 30 lost samples'):
        rec.ticks_since_arm().window(10, 40, PERIOD)
    _repair(rec, held)
    win = rec.ticks_since_arm().window(10, 40, PERIOD)
    np.testing.assert_array_equal(win['velocity'], np.arange(10, 50))


def test_a_window_waits_for_the_setpoints_of_its_commands():
    # The setpoint follows its command: taken after it, the window waits for it.
    late = {('controller/setpoint', k) for k in range(30, TICKS)}
    rec, held = _feed(late=late)
    with pytest.raises(Incomplete, match='controller/setpoint: 10 setpoints'):
        rec.ticks_since_arm().window(20, 20, PERIOD)
    rec.ticks_since_arm().window(0, 30, PERIOD)  # complete before them
    _repair(rec, held)
    win = rec.ticks_since_arm().window(20, 20, PERIOD)
    np.testing.assert_array_equal(win['voltage'], np.arange(20, 40) / 10)


def test_too_few_ticks_is_incomplete_and_a_time_jump_is_not():
    ticks = _feed()[0].ticks_since_arm()
    with pytest.raises(Incomplete, match='14 of 20 ticks recorded'):
        ticks.window(50, 20, PERIOD)
    ticks.stamps = ticks.stamps.copy()
    ticks.stamps[40:] += 5 * PERIOD  # the simulator's clock jumped: a defect, not a delay
    with pytest.raises(RecordingError, match='simulation time jumps by 6 periods') as exc:
        ticks.window(30, 20, PERIOD)
    assert not isinstance(exc.value, Incomplete)


def test_a_command_that_answers_no_tick_is_out_of_step():
    rec, _ = _feed()
    stream = rec._streams['motor/voltage_command']
    # A watchdog's 0 V published between tick 44's samples and the command answering it.
    seq, src, raw = stream.snapshot()
    items = list(zip(seq.tolist(), src.tolist(), raw))
    items.insert(44, (None, int(src[44]) - 1, serialize_message(Float64(data=0.0))))
    stream.clear()
    for n, (_, s, r) in enumerate(items):
        stream.add(r, {'publication_sequence_number': FIRST_SEQ['motor/voltage_command'] + n,
                       'source_timestamp': s})
    ticks = rec.ticks_since_arm()
    # Up to tick 44 every command answers its own tick.
    win = ticks.window(0, 44, PERIOD)
    np.testing.assert_array_equal(win['voltage'], np.arange(44) / 10)
    ticks.window(0, 45, PERIOD)  # tick 44 itself is answered (by the 0 V): not out of step
    with pytest.raises(RecordingError, match='out of step with the ticks from tick 15') as exc:
        ticks.window(30, 20, PERIOD)
    assert not isinstance(exc.value, Incomplete)


def test_each_command_gets_the_setpoint_it_was_computed_with():
    rec, _ = _feed(setpoints=False)
    # The controller publishes the setpoint of each command right after it, same sequence
    # numbers; the recorder took them from tick 2 on, and tick 20's not yet.
    for k in range(2, TICKS):
        if k == 20:
            continue
        info = {'publication_sequence_number': FIRST_SEQ['motor/voltage_command'] + k,
                'source_timestamp': 1_000_000_000 + 40_000 * (k + 1) + 5_000}
        rec._streams['controller/setpoint'].add(
            serialize_message(Float64(data=0.0 if k < 30 else 36.652)), info)
    want = np.array([np.nan] * 2 + [0.0] * 28 + [36.652] * (TICKS - 30))
    want[20] = np.nan
    np.testing.assert_array_equal(rec.applied_setpoints(), want)
    np.testing.assert_array_equal(rec.applied_setpoints(25), want[25:])
    ticks = rec.ticks_since_arm()
    np.testing.assert_array_equal(ticks.values('controller/setpoint'), want)
    assert int(np.flatnonzero(ticks.values('controller/setpoint') == 36.652)[0]) == 30
