# Rig "trip": the paper's drive with an overcurrent protection.  The bridge trips (0 V, latched
# until ~/clear_fault or ~/reset) after the armature current exceeds 550 A for 5 ms: above what
# the paper's ITAE gains draw on the paper's step (about 505 A: the 523 A current limit holds),
# below what aggressive gains draw (kp = 10, ki = 100, kd = 10, wd = 50 overshoot past 550 A).
/**/motor_sim:  # any namespace (the rigs of dcmotor hil are /rig0, /rig1, ...)
  ros__parameters:
    overcurrent_trip: 550.0
    overcurrent_trip_time: 0.005
