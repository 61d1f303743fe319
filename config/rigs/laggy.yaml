# Rig "laggy": a cheap digital drive.  Two more periods of transport and computation delay
# (the command answering tick k acts over [k + 2, k + 3)), noisy sensors (0.2 rad/s of tacho
# noise, 2 A of current noise, seeded), both read by a 10-bit ADC over +-5 V (one code: 0.358
# rad/s, 1.02 A; saturation at 183.26 rad/s and 523 A), and a bridge that ignores inputs below
# 50 mV (1 % of its 5 V input range).
/**/motor_sim:  # any namespace (the rigs of dcmotor hil are /rig0, /rig1, ...)
  ros__parameters:
    command_delay: 2
    velocity_noise_std: 0.2
    current_noise_std: 2.0
    noise_seed: 1
    adc_bits: 10
    sensor_full_scale: 5.0
    converter_dead_zone: 0.05
