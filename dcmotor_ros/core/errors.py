# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Exceptions of dcmotor_ros: every one derives from :class:`DcMotorError`.

The core never logs and never exits; it raises one of these and lets the caller (a node, the
`dcmotor` command) turn it into a log line, a rejected parameter set or an exit code.  Each
error also subclasses the built-in it stands for (as python-control's do), so that
``except ValueError`` still catches a :class:`ConfigError`.  The errors of the ROS side
(:mod:`dcmotor_ros.ros.client`, :mod:`dcmotor_ros.hil.errors`) are rooted here too.
"""

__all__ = ['DcMotorError', 'ConfigError', 'CheckpointError', 'IdentificationError',
           'FitError', 'Interrupted']


class DcMotorError(Exception):
    """Base class of every error of dcmotor_ros."""


class ConfigError(DcMotorError, ValueError):
    """A configuration value or file is invalid; the message names the key (and the file)."""


class CheckpointError(DcMotorError):
    """A GA checkpoint file cannot be read or does not match the run it should continue."""


class IdentificationError(DcMotorError, ValueError):
    """Recordings unfit for identification, or a fit that cannot be made; says which and why."""


class FitError(DcMotorError, RuntimeError):
    """An identification ran on valid recordings and determined none of its parameters."""


class Interrupted(DcMotorError):
    """The run was stopped from outside (SIGINT, SIGTERM, shutdown) before it finished."""
