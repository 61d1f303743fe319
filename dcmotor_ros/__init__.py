# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""dcmotor_ros: simulated hardware-in-the-loop velocity control of a DC motor in ROS 2."""

__version__ = '0.1.0'

import os as _os

if 'DCMOTOR_PARENT_PID' in _os.environ:  # a child of dcmotor hil/bringup: die with it
    from dcmotor_ros.ros.lifetime import die_with_parent as _die_with_parent
    _die_with_parent()
