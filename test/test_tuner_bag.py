# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""The run's rosbag2: written with rosbags, read back, re-scored to the logged cost."""

import os
import re
import signal
import struct
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from rosbags.rosbag2 import WriterError

from dcmotor_ros.core.metrics import step_info
from dcmotor_ros.core.objective import Objective
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.core.config import ControllerParams, PlantParams
from dcmotor_ros.hil import bag
from dcmotor_ros.hil.errors import BagError, BagWarning
from dcmotor_ros.hil.records import Evaluation, Recording, check_recording

GAINS = np.array([[9.917, 7.689, 3.804, 2.019], [3.0, 1.0, 0.5, 10.0], [0.5, 0.0, 0.0, 5.0]])


def _evaluations(objective, rigs=('/rig0', '/rig1')):
    """Yield (recording, evaluation) of GAINS on the model, laid out like live recordings."""
    resp = simulate(PlantParams(), ControllerParams(), GAINS, Scenario(horizon=0.2))
    clock = {r: 1_000_000_000 for r in rigs}
    for i in range(GAINS.shape[0]):
        rig = rigs[i % len(rigs)]
        rec = Recording.from_response(resp, i, rig, clock[rig])
        clock[rig] = int(rec.stamps[-1]) + 7_000_000  # idle ticks between evaluations
        r = rec.response(GAINS[i])
        cost = float(objective.score_response(r)[0])
        info = {k: float(v[0]) for k, v in step_info(r.t, r.velocity, r.reference,
                                                     r.voltage).items()}
        ev = Evaluation(generation=0, individual=i, gains=tuple(GAINS[i]), cost=cost,
                        rig=rig, metrics=info, start_ns=int(rec.stamps[0]),
                        end_ns=int(rec.stamps[-1]), samples=len(rec))
        yield rec, ev


def _mcap_statistics(path):
    """Read the Statistics record (op 0x0B) of an MCAP file's summary, independently."""
    data = open(path, 'rb').read()
    assert data[:8] == b'\x89MCAP0\r\n' and data[-8:] == b'\x89MCAP0\r\n'
    footer = data[-8 - 20 - 9:-8]
    assert footer[0] == 0x02
    summary_start, summary_offset_start = struct.unpack_from('<QQ', footer, 9)
    pos = summary_start
    while pos < summary_offset_start:
        op, length = struct.unpack_from('<BQ', data, pos)
        if op == 0x0B:
            body = data[pos + 9:pos + 9 + length]
            count, = struct.unpack_from('<Q', body, 0)
            n_schemas, n_channels = struct.unpack_from('<HI', body, 8)
            n_chunks, = struct.unpack_from('<I', body, 22)
            start, end = struct.unpack_from('<QQ', body, 26)
            return {'message_count': count, 'channels': n_channels, 'schemas': n_schemas,
                    'chunks': n_chunks, 'start': start, 'end': end}
        pos += 9 + length
    return None


@pytest.mark.parametrize('storage', bag.STORAGES)
def test_bag_round_trip_reproduces_costs(tmp_path, storage):
    objective = Objective.parse('itae+0.1*overshoot')
    path = tmp_path / 'run'
    written = []
    with bag.BagWriter(path, storage, custom_data={'fitness': str(objective)}) as writer:
        for rec, ev in _evaluations(objective):
            writer.write_recording(rec)
            writer.write_evaluation(ev)
            written.append((rec, ev))
    writer.close()  # idempotent
    n = len(written[0][0])
    topics = bag.bag_topics(path)
    assert topics['/ga_tuner/evaluation'] == ('diagnostic_msgs/msg/DiagnosticStatus', 3)
    assert topics['/rig0/motor/velocity'] == ('std_msgs/msg/Float64', 2 * n)
    assert topics['/rig1/motor/joint_states'] == ('sensor_msgs/msg/JointState', n)
    assert topics['/rig0/setpoint'] == ('std_msgs/msg/Float64', 2)
    assert set(topics) == {f'/rig{i}/{t}' for i in (0, 1) for t in bag.RIG_TOPICS} | {
        '/ga_tuner/evaluation'}

    evs = bag.read_evaluations(path)
    assert [e.individual for e in evs] == [0, 1, 2]
    for (rec, ev), back in zip(written, evs):
        assert back.to_dict() == ev.to_dict()  # every field, floats bit for bit
        got = bag.read_recording(path, back)
        assert np.array_equal(got.stamps, rec.stamps)
        assert np.array_equal(got.velocity, rec.velocity)
        assert np.array_equal(got.setpoint, rec.setpoint)
        assert check_recording(got, n, 1_000_000) == ''
        assert float(objective.score_response(got.response())[0]) == back.cost
    if storage == 'mcap':
        stats = _mcap_statistics(next(path.glob('*.mcap')))
        assert stats['message_count'] == sum(c for _, c in topics.values())
        assert stats['channels'] == len(topics)
        assert stats['start'] == 1_000_000_000


def test_a_split_bag_lists_its_closed_files_and_reads_as_one(tmp_path):
    objective = Objective.parse('itae')
    path = tmp_path / 'run'
    written = list(_evaluations(objective))
    with bag.BagWriter(path) as writer:
        writer.split()  # nothing written yet: no file
        for rec, ev in written:
            writer.write_recording(rec)
            writer.write_evaluation(ev)
            writer.split()
    assert writer.files == ['run_0.mcap', 'run_1.mcap', 'run_2.mcap']
    assert sorted(os.listdir(path)) == ['metadata.yaml', 'run_0.mcap', 'run_1.mcap',
                                        'run_2.mcap']
    for name in writer.files:  # each file is closed: its own summary
        assert _mcap_statistics(path / name)['message_count'] == 1 + 4 * len(written[0][0]) + 1
    n = len(written[0][0])
    topics = bag.bag_topics(path)
    assert topics['/ga_tuner/evaluation'] == ('diagnostic_msgs/msg/DiagnosticStatus', 3)
    assert topics['/rig0/motor/velocity'] == ('std_msgs/msg/Float64', 2 * n)
    evs = bag.read_evaluations(path)
    assert [e.to_dict() for e in evs] == [ev.to_dict() for _, ev in written]
    for back in evs:
        got = bag.read_recording(path, back)
        assert float(objective.score_response(got.response())[0]) == back.cost


def _three_pieces(path, storage='mcap'):
    """Write the evaluations of ``_evaluations`` as a bag of three pieces, one in each."""
    written = list(_evaluations(Objective.parse('itae')))
    with bag.BagWriter(path, storage) as writer:
        for rec, ev in written:
            writer.write_recording(rec)
            writer.write_evaluation(ev)
            writer.split()
    return [path / name for name in writer.files], written


def _damage(file, how):
    """Damage a piece: overwrite its middle half, cut it in half, or delete it."""
    size = file.stat().st_size
    if how == 'corrupted':
        with open(file, 'r+b') as fh:
            fh.seek(size // 4)
            fh.write(b'\xff' * (size // 2))
    elif how == 'truncated':
        os.truncate(file, size // 2)
    else:
        file.unlink()


@pytest.mark.parametrize('how', ['corrupted', 'truncated', 'deleted'])
@pytest.mark.parametrize('storage', bag.STORAGES)
def test_a_damaged_piece_is_skipped_with_a_warning_naming_it(tmp_path, storage, how):
    path = tmp_path / 'run'
    files, written = _three_pieces(path, storage)
    _damage(files[1], how)
    with pytest.warns(BagWarning) as caught:
        evs = bag.read_evaluations(path)
    (line,) = [str(w.message) for w in caught]  # one line, naming the file and why
    assert line.startswith(f'{files[1]}: cannot be read (')
    assert line.endswith(f'); skipped, the other pieces of {path} are read')
    assert ('(missing)' in line) == (how == 'deleted')
    assert [e.to_dict() for e in evs] == [written[0][1].to_dict(), written[2][1].to_dict()]
    lines = []
    for rec, ev in (written[0], written[2]):  # the other pieces' recordings, tick for tick
        got = bag.read_recording(path, ev, warn=lines.append)
        assert np.array_equal(got.stamps, rec.stamps)
        assert np.array_equal(got.velocity, rec.velocity)
    topics = bag.bag_topics(path, warn=lines.append)
    assert topics['/ga_tuner/evaluation'] == ('diagnostic_msgs/msg/DiagnosticStatus', 2)
    assert topics['/rig0/motor/velocity'] == ('std_msgs/msg/Float64', 2 * len(written[0][0]))
    assert '/rig1/motor/velocity' not in topics  # only in the damaged piece
    assert lines and all(line.startswith(f'{files[1]}: cannot be read (') for line in lines)
    # The damaged piece's own recording: an error naming it, not a count of missing ticks.
    with pytest.raises(BagError, match=rf'evaluation 0\.1 may lie in a piece that cannot be '
                       rf'read: {re.escape(str(files[1]))} \('):
        bag.read_recording(path, written[1][1], warn=lines.append)


def test_a_piece_that_reads_short_of_its_index_is_skipped(tmp_path):
    # A message record made unrecognizable: rosbags passes over it without a word.
    path = tmp_path / 'run'
    files, written = _three_pieces(path)
    data = bytearray(files[1].read_bytes())
    t = int(written[1][0].stamps[5])
    at = data.index(struct.pack('<QQ', t, t)) - 15  # opcode, length, channel, sequence
    assert data[at] == 0x05
    data[at] = 0x0F
    files[1].write_bytes(bytes(data))
    lines = []
    assert [e.individual for e in bag.read_evaluations(path, warn=lines.append)] == [0, 2]
    n = 1 + 4 * len(written[1][0]) + 1
    assert lines == [f'{files[1]}: cannot be read ({n - 1} of the {n} messages its index counts '
                     f'could be read); skipped, the other pieces of {path} are read']


@pytest.mark.parametrize('storage', bag.STORAGES)
def test_a_bag_of_damaged_pieces_only_is_one_error_naming_each(tmp_path, storage):
    path = tmp_path / 'run'
    files, _ = _three_pieces(path, storage)
    for file, how in zip(files, ('corrupted', 'truncated', 'deleted')):
        _damage(file, how)
    lines = []
    with pytest.raises(BagError) as err:
        bag.read_evaluations(path, warn=lines.append)
    text = str(err.value)
    assert text.startswith(f'{path}: no piece of the bag can be read: {files[0]}: ')
    assert f'; {files[1]}: ' in text and text.endswith(f'; {files[2]}: missing')
    assert lines == []  # the error says it all, once
    with pytest.raises(BagError, match='no piece of the bag can be read'):
        bag.bag_topics(path)


def test_an_unreadable_metadata_file_is_an_error_naming_it(tmp_path):
    path = tmp_path / 'run'
    _three_pieces(path)
    meta = path / 'metadata.yaml'
    meta.write_text('rosbag2_bagfile_information: [')
    with pytest.raises(BagError, match=rf'^{re.escape(str(meta))}: cannot be read as YAML \('):
        bag.read_evaluations(path)
    meta.write_text('something: else\n')
    with pytest.raises(BagError, match=rf'^{re.escape(str(meta))}: not a rosbag2 metadata'):
        bag.read_custom_data(path)
    meta.unlink()
    with pytest.raises(BagError, match=rf'^{re.escape(str(path))}: not a rosbag2 directory'):
        bag.bag_topics(path)


#: A writer that closes two generations, writes a third and is killed with SIGKILL mid-file.
KILLED_WRITER = textwrap.dedent('''
    import os, signal, sys
    sys.path.insert(0, sys.argv[2])
    from test_tuner_bag import _evaluations
    from dcmotor_ros.core.objective import Objective
    from dcmotor_ros.hil import bag
    writer = bag.BagWriter(sys.argv[1])
    for g, (rec, ev) in enumerate(_evaluations(Objective.parse('itae'))):
        writer.write_recording(rec)
        writer.write_evaluation(ev)
        if g < 2:
            writer.split()
    os.kill(os.getpid(), signal.SIGKILL)
''')


def test_sigkill_while_writing_keeps_every_closed_file_readable(tmp_path):
    path = tmp_path / 'run'
    here = os.path.dirname(os.path.abspath(__file__))
    proc = subprocess.run([sys.executable, '-c', KILLED_WRITER, str(path), here],
                          cwd=os.path.dirname(here), timeout=120, capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    assert (path / 'run_2').is_dir()  # the file in flight, left aside
    evs = bag.read_evaluations(path)  # plain rosbags, no recovery
    assert [e.individual for e in evs] == [0, 1]
    objective = Objective.parse('itae')
    for back in evs:
        got = bag.read_recording(path, back)
        assert float(objective.score_response(got.response())[0]) == back.cost


def test_rejected_evaluation_round_trips(tmp_path):
    ev = Evaluation(generation=2, individual=5, gains=(1.0, 2.0, 3.0, 0.5), cost=1e9,
                    status='rejected', reason='wd: must be > 0', rig='/rig0', attempts=1)
    with bag.BagWriter(tmp_path / 'b') as writer:
        writer.write_evaluation(ev, stamp_ns=123)
    assert bag.read_evaluations(tmp_path / 'b') == [ev]
    with pytest.raises(RuntimeError, match='closed'):
        writer.write_evaluation(ev, 5)


def test_bad_storage_and_existing_path(tmp_path):
    with pytest.raises(ValueError, match='storage'):
        bag.BagWriter(tmp_path / 'x', 'rosbag1')
    (tmp_path / 'y').mkdir()
    with pytest.raises(WriterError, match='exists already'):
        bag.BagWriter(tmp_path / 'y')


def test_check_recording_names_the_defect():
    resp = simulate(PlantParams(), ControllerParams(), GAINS[:1], Scenario(horizon=0.1))
    rec = Recording.from_response(resp, 0, '/rig0', 0)
    assert check_recording(rec, 101, 1_000_000) == ''
    assert check_recording(rec, 102, 1_000_000) == '101 of 102 ticks recorded'
    rec.stamps = rec.stamps.copy()
    rec.stamps[50:] += 3_000_000
    assert 'gap of 4 ticks after tick 49' in check_recording(rec, 101, 1_000_000)
