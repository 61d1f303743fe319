# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Why a live evaluation, a tuning run or the reading of a bag did not go through.

The errors are rooted in DcMotorError; :class:`BagWarning` is the warning of a bag piece that
cannot be read and is skipped.
"""

from dcmotor_ros.core.errors import DcMotorError, Interrupted

__all__ = ['Interrupted', 'Cancelled', 'RigFault', 'RigMissing', 'NotAController',
           'NotASimulator', 'Diverged', 'NoValidEvaluation', 'BagError', 'BagWarning']


class Cancelled(DcMotorError, RuntimeError):
    """A run was cancelled (``~/cancel``): the evaluations in flight finished, no new one began."""


class RigFault(DcMotorError, RuntimeError):
    """One attempt failed because of the rig (gap, lost samples, no answer); retry it."""


class RigMissing(DcMotorError, LookupError):
    """A rig's nodes are not there (after waiting); ``missing`` names what is missing."""

    def __init__(self, message: str, missing: list | tuple = ()) -> None:
        super().__init__(message)
        self.missing = list(missing)


class NotAController(DcMotorError, TypeError):
    """The target node does not declare kp, ki, kd and wd: the tuner refuses to write to it."""


class NotASimulator(NotAController):
    """
    The rig's simulator node does not publish the rig's ``motor/velocity``: not a motor_sim.

    A :class:`NotAController` too, so that whatever refuses a rig whose controller is not a
    pid_controller refuses this one the same way.
    """


class NoValidEvaluation(DcMotorError, RuntimeError):
    """
    A run ended without one valid live evaluation: no gain set passed on the rig.

    Its results document and report are written (status ``failed``, with the reason), its tuned
    parameter files are not.
    """


class Diverged(DcMotorError, ArithmeticError):
    """The loop diverged with the gains under test (a non-finite command): penalize, no retry."""


class BagError(DcMotorError, ValueError):
    """
    A bag cannot be read: its ``metadata.yaml``, or every one of its pieces.

    The message names the bag and each file with the reason it cannot be read.
    """


class BagWarning(UserWarning):
    """A piece (storage file) of a bag cannot be read: it is skipped, the others are read."""
