# Benchmark rig "noisy": the heavy rig's friction with two periods of command delay, 0.05 rad/s
# of tacho noise and 0.5 A of current noise (seeded), read by a 12-bit ADC over +-5 V.
/**/motor_sim:
  ros__parameters:
    inertia: 1.0
    viscous_friction: 0.3
    coulomb_friction: 8.0
    breakaway_friction: 10.0
    stribeck_velocity: 0.5
    command_delay: 2
    velocity_noise_std: 0.05
    current_noise_std: 0.5
    noise_seed: 3
    adc_bits: 12
    sensor_full_scale: 5.0
