# Rig "trip": the paper's drive with an overcurrent protection.  The bridge trips (0 V, latched
# until ~/clear_fault or ~/reset) after the armature current exceeds 550 A for 5 ms: above what
# the controller's 523 A current limit lets any gains draw on the paper's step (1.05 x 523 A =
# 549 A; docs/controller.md), below what aggressive gains (kp = 10, ki = 100, kd = 10, wd = 50)
# draw with that limit law off (back_emf_gain = 0, current_slew_rate = 0).
/**/motor_sim:  # any namespace (the rigs of dcmotor hil are /rig0, /rig1, ...)
  ros__parameters:
    overcurrent_trip: 550.0
    overcurrent_trip_time: 0.005
