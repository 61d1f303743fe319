# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Exceptions raised by the numerical core.

The core never logs and never exits; it raises one of these and lets the caller (a node, the
`dcmotor` command) turn it into a log line, a rejected parameter set or an exit code.
"""

__all__ = ['DcMotorError', 'ConfigError', 'CheckpointError', 'IdentificationError']


class DcMotorError(Exception):
    """Base class of every error the core raises."""


class ConfigError(DcMotorError, ValueError):
    """A configuration value or file is invalid; the message names the key (and the file)."""


class CheckpointError(DcMotorError):
    """A GA checkpoint file cannot be read or does not match the run it should continue."""


class IdentificationError(DcMotorError, ValueError):
    """Recordings unfit for identification, or a fit that cannot be made; says which and why."""
