# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""``dcmotor hil``'s progress off a terminal: a line per live generation, few for the model's."""

from dcmotor_ros.commands.hil import ProgressLines


def _progress(stage, valid):
    return {'stage': stage, 'valid': str(valid), 'rejected': '0', 'failed': '0',
            'retries': '0'}


def test_every_live_generation_gets_a_line():
    lines = ProgressLines(period=2.0)
    # Live generations 0.1 s apart: each adds valid evaluations, each is said.
    said = [lines(_progress('ga', 10 * (g + 1)), 10 * (g + 1), 50, 0.1 * g) for g in range(5)]
    assert said == [True] * 5


def test_a_model_ga_is_said_at_its_start_every_period_and_at_its_end():
    lines = ProgressLines(period=2.0)
    # 300 generations of a GA on the model, 10 ms apart, the live counts unchanged (6 valid).
    said = [lines(_progress('ga', 6), 25 * (g + 1), 7500, 0.01 * g) for g in range(300)]
    assert [g for g, s in enumerate(said) if s] == [0, 200, 299]
    # A new stage is said at once, whatever the time since the last line.
    assert lines(_progress('calibration', 10), 10, 10, 2.995)
