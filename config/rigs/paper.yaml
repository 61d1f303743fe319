# Rig "paper": the seed paper's ideal drive, exactly the batch model of today (every effect of
# docs/rigs.md off, as in config/motor_sim.yaml).  The reference the other rigs depart from.
#   dcmotor simulate --config config/rigs/paper.yaml
#   dcmotor hil --sim-params config/rigs/paper.yaml
/**/motor_sim:  # any namespace (the rigs of dcmotor hil are /rig0, /rig1, ...)
  ros__parameters:
    coulomb_friction: 0.0
    breakaway_friction: 0.0
    command_delay: 0
    velocity_noise_std: 0.0
    current_noise_std: 0.0
    adc_bits: 0
    sensor_full_scale: 0.0
    converter_dead_zone: 0.0
    thermal_resistance: 0.0
    overcurrent_trip: 0.0
