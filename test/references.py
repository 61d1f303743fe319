# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Independent references of the tests: the drive built from its physics, not from the core.

The matrices are written here from the equations of docs/controller.md and discretized by
python-control, so that a test comparing the core with them shares no code with
``dcmotor_ros.core.plant``.
"""

import control as ct
import numpy as np

from dcmotor_ros.core.config import PlantParams

__all__ = ['reference_plant']


def reference_plant(p: PlantParams) -> ct.StateSpace:
    """
    Build the drive as a discrete-time system from the physics (not from the core).

    States ``[w_m, i_m, w, i_a, v_c]``; inputs ``[u, T_load]``; outputs ``[w_m, i_m, w]``.
    """
    a = np.zeros((5, 5))
    b = np.zeros((5, 2))
    # tacho and current sensor, in rad/s and A
    a[0, 0], a[0, 2] = -1.0 / p.tacho_time_constant, 1.0 / p.tacho_time_constant
    a[1, 1] = -1.0 / p.current_sensor_time_constant
    a[1, 3] = 1.0 / p.current_sensor_time_constant
    # J dw/dt = K i_a - b w - T_load
    a[2, 2], a[2, 3], b[2, 1] = -p.viscous_friction / p.inertia, p.motor_constant / p.inertia, \
        -1.0 / p.inertia
    # La di/dt = v_c - Ra i_a - K w
    a[3, 2] = -p.motor_constant / p.armature_inductance
    a[3, 3] = -p.armature_resistance / p.armature_inductance
    a[3, 4] = 1.0 / p.armature_inductance
    # tau_c dv_c/dt = Kc u - v_c
    a[4, 4], b[4, 0] = -1.0 / p.converter_time_constant, \
        p.converter_gain / p.converter_time_constant
    c = np.eye(5)[:3]
    return ct.c2d(ct.ss(a, b, c, np.zeros((3, 2))), p.dt, method='zoh')
