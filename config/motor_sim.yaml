# motor_sim parameters: the seed paper's drive (Tables 1 and 3). Load with
# `ros2 run dcmotor_ros motor_sim --ros-args --params-file config/motor_sim.yaml`
# or `dcmotor simulate --config config/motor_sim.yaml`. The section applies to motor_sim in any
# namespace (`-r __ns:=/rig0`); rate_hz and mode are read-only (start-up values).
'/**/motor_sim':
  ros__parameters:
    # Sample and PWM rate; the plant is discretized exactly (zero-order hold) at 1/rate_hz [Hz]
    rate_hz: 1000.0
    # H-bridge gain, 240 V / 5 V [V/V]
    converter_gain: 48.0
    # H-bridge first-order lag [s]
    converter_time_constant: 0.0005
    # Converter control input saturation, +- [V]
    input_limit: 5.0
    # Armature resistance Ra [Ohm]
    armature_resistance: 0.0099
    # Armature inductance La [H]
    armature_inductance: 0.00073
    # Back-emf and torque constant K [V/(rad/s) = N m/A]
    motor_constant: 1.23
    # Moment of inertia J [kg m^2]
    inertia: 1.94
    # Viscous friction b [N m/(rad/s)]
    viscous_friction: 0.0
    # Current sensor gain, 5/523 [V/A]
    current_sensor_gain: 0.009560229445506692
    # Current sensor lag [s]
    current_sensor_time_constant: 0.0008
    # Tacho-generator gain, 5/183.26 [V/(rad/s)]
    tacho_gain: 0.02728364072901888
    # Tacho-generator lag [s]
    tacho_time_constant: 0.025
    # 'realtime': a timer at rate_hz, the latest command held; 'lockstep': tick k+1 only after the command for tick k arrived
    mode: 'realtime'
    # No voltage command for this long -> 0 V applied (drive disabled) until commands resume; 0 disables the watchdog [s]
    watchdog_timeout: 0.1
    # Standard deviation of white noise added to the published tacho velocity [rad/s]
    velocity_noise_std: 0.0
    # Seed of the tacho noise generator
    noise_seed: 0
