# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Hardware-in-the-loop tuning through the live ROS loop: recordings, the bag, the rig runner.

``records``, ``bag``, ``safety``, ``settings`` and ``tuning`` need no rclpy (a bag can be read
and re-scored anywhere); ``recorder``, ``runner`` and ``pool`` drive rigs (a ``motor_sim`` +
``pid_controller`` pair per namespace) over ROS 2; ``tuning`` is the job of the ``ga_tuner``
node in ``model``, ``hil``, ``hybrid`` or ``calibrated`` mode (``calibration``: identify the
live rig, tune its model, verify live); ``supervisor`` and ``processes`` start and watch the
processes of ``dcmotor hil``.
"""
