# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Tuning through the live ROS loop: the ga_tuner's job in model, hil, hybrid or calibrated mode.

``records``, ``bag``, ``bagpieces``, ``safety``, ``settings``, ``errors``, ``calibration`` and
``tuning`` need no rclpy (a bag can be read and re-scored anywhere); ``recorder``, ``runner``
and ``pool`` drive rigs (a ``motor_sim`` + ``pid_controller`` pair per namespace) over ROS 2,
the runner with ``link`` (its calls and bounded waits), ``presence`` (the rig checks), ``rest``,
``window`` (a step's recording) and ``simstatus`` (the simulator's status and trips);
``tuning`` is the job of the ``ga_tuner`` node in ``model``, ``hil``, ``hybrid`` or
``calibrated`` mode (``calibration``: identify the live rig, tune its model, verify live);
``supervisor`` starts and watches the processes of ``dcmotor hil`` and ``dcmotor bringup``, in
the isolated domain that ``processes`` picks for ``dcmotor hil``.
"""
