# motor_sim parameters: the seed paper's drive (Tables 1 and 3). Load with
# `ros2 run dcmotor_ros motor_sim --ros-args --params-file config/motor_sim.yaml`
# or `dcmotor simulate --config config/motor_sim.yaml`. The section applies to motor_sim in any
# namespace (`-r __ns:=/rig0`); rate_hz, mode and the scheduling are read-only (start-up values).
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
    # Kinetic (Coulomb) friction torque T_C [N m]
    coulomb_friction: 0.0
    # Static friction at standstill T_brk; 0 means equal to coulomb_friction, else must be >= it [N m]
    breakaway_friction: 0.0
    # Velocity scale w_s of the Stribeck fall from breakaway to Coulomb friction [rad/s]
    stribeck_velocity: 0.1
    # Extra transport/computation delay: the command answering tick k is applied over [k + d, k + d + 1) [ticks]
    command_delay: 0
    # Standard deviation of white noise added to the measured (tacho) velocity [rad/s]
    velocity_noise_std: 0.0
    # Standard deviation of white noise added to the measured current [A]
    current_noise_std: 0.0
    # Seed of the generator of the tacho and current noise
    noise_seed: 0
    # Quantization of both sensor signals over +-sensor_full_scale (2^adc_bits codes); 0 = ideal [bits]
    adc_bits: 0
    # Sensor voltage range, +-; both measurements saturate there (5 V: 523 A, 183.26 rad/s); 0 = no saturation [V]
    sensor_full_scale: 0.0
    # Converter input magnitude below which the bridge outputs 0 V (linear beyond it, offset by the dead zone); after the input saturation [V]
    converter_dead_zone: 0.0
    # alpha of Ra(T) = Ra (1 + alpha (T - ambient_temperature)); copper 0.00393 [1/K]
    resistance_temperature_coefficient: 0.0
    # Winding-to-ambient thermal resistance: the winding heats by the copper losses i^2 Ra(T) over it; 0 = no heating [K/W]
    thermal_resistance: 0.0
    # Winding thermal time constant [s]
    thermal_time_constant: 600.0
    # Ambient temperature, at which Ra = armature_resistance [degC]
    ambient_temperature: 25.0
    # The bridge trips (0 V, latched until ~/clear_fault or ~/reset) after abs(i_a) > overcurrent_trip for overcurrent_trip_time; 0 = never [A]
    overcurrent_trip: 0.0
    # How long abs(i_a) must exceed overcurrent_trip to trip (rounded up to whole periods, at least one) [s]
    overcurrent_trip_time: 0.005
    # 'realtime': a timer at rate_hz, the latest command held; 'lockstep': tick k+1 only after the command for tick k arrived
    mode: 'realtime'
    # No voltage command for this long -> 0 V applied (drive disabled) until commands resume; 0 disables the watchdog [s]
    watchdog_timeout: 0.1
    # Real time: the most ticks one late timer call runs, with the command held over them; after a longer stall the simulated time waits (the debt dropped, an overrun counted), so the controller answers every tick of the plant but those [ticks]
    max_catch_up: 2
    # Lockstep: the longest a ~/pause holds the simulated time without being renewed (another ~/pause); then the loop runs on, so a client that died while it held a pause leaves no frozen rig; 0: a pause holds until ~/pause false [s]
    pause_lease: 30.0
    # Offer ~/reset (state back to rest); false: no ~/reset, as a real rig cannot be put back at rest by a service
    reset_service: true
    # hardware_id of the /diagnostics status (the rig); '': the node namespace
    hardware_id: ''
    # 0: normal scheduling; 1-99: SCHED_FIFO at this priority for every thread of the node (needs CAP_SYS_NICE or an rtprio limit; refused: one warning, normal scheduling); real time only (motor_sim mode 'realtime', pid_controller use_sim_time false)
    realtime_priority: 0
    # Cores the node runs on, a CPU list such as '1', '0,1' or '0-3'; '': any core (a core the process may not use: refused at start-up)
    cpu_affinity: ''
    # Lock the process memory at start-up (mlockall), so no page of it is swapped out or faulted in again during the ticks (refused: one warning)
    lock_memory: false
