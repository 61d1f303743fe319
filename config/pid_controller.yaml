# pid_controller parameters: the paper's ITAE gains (Table 4) and the derived current PI.
# Load with `ros2 run dcmotor_ros pid_controller --ros-args --params-file config/pid_controller.yaml`.
# The section applies to pid_controller in any namespace (`-r __ns:=/rig0`); rate_hz is
# read-only, as is the scheduling (start-up values).
'/**/pid_controller':
  ros__parameters:
    # Velocity PID proportional gain (paper Kp) [V/V]
    kp: 9.917
    # Velocity PID integral gain (paper Ki) [1/s]
    ki: 7.689
    # Velocity PID derivative gain (paper Kd) [s]
    kd: 3.804
    # Derivative filter cut-off (paper wd, Simulink N) [rad/s]
    wd: 2.019
    # Current PI proportional gain [V/V]
    current_kp: 0.3181583333333333
    # Current PI integral gain [1/s]
    current_ki: 4.31475
    # Limit of the current reference (velocity PID output), +-; 523 A is the current sensor full scale (5 V) [A]
    current_limit: 523.0
    # Limit of the voltage command (current PI output), +- [V]
    voltage_limit: 5.0
    # Back-emf compensation: command volts added per rad/s of measured velocity (K / Kc of the drive: 1.23 / 48); 0 = off [V/(rad/s)]
    back_emf_gain: 0.025625
    # Slew limit of the current reference beyond current_slew_band (no limit within it); 0 = off [A/s]
    current_slew_rate: 20000.0
    # Fraction of current_limit within which the current reference is not slew limited
    current_slew_band: 0.3
    # Protection envelope: abs(measured current) above it latches the safe state in that tick (setpoint 0, brake, velocity PID integrator and filter reset) until a state reset; 0 = off [A]
    trip_current: 0.0
    # Protection envelope: abs(measured velocity) above it latches the safe state in that tick, as trip_current; 0 = off [rad/s]
    trip_velocity: 0.0
    # Braking current reference per rad/s of measured velocity in the safe state, clipped to half of the smaller of trip_current (when on) and current_limit (20 J / K of the drive: a 20 rad/s stop) [A/(rad/s)]
    trip_brake_gain: 31.54471544715447
    # Anti-windup of both integrators
    antiwindup: 'conditional'
    # Back-calculation tracking time constant of the velocity PID (>= the sample period) [s]
    tracking_time: 0.1
    # Back-calculation tracking time constant of the current PI (>= the sample period) [s]
    current_tracking_time: 0.01
    # Input of the derivative term: the error, or minus the measurement (no kick on setpoint steps)
    derivative_on: 'error'
    # Tacho gain the controller assumes (converts rad/s to tacho volts) [V/(rad/s)]
    tacho_gain: 0.02728364072901888
    # Current sensor gain the controller assumes (converts A to sensor volts) [V/A]
    current_sensor_gain: 0.009560229445506692
    # Control rate: one command per measurement tick [Hz]
    rate_hz: 1000.0
    # No measurement for this long -> 0 V commanded and integrators held until measurements resume; 0 disables [s]
    watchdog_timeout: 0.1
    # Period of the state published on /diagnostics [s]
    diagnostics_period: 1.0
    # hardware_id of the /diagnostics status (the rig); '': the node namespace
    hardware_id: ''
    # 0: normal scheduling; 1-99: SCHED_FIFO at this priority for every thread of the node (needs CAP_SYS_NICE or an rtprio limit; refused: one warning, normal scheduling); real time only (motor_sim mode 'realtime', pid_controller use_sim_time false)
    realtime_priority: 0
    # Cores the node runs on, a CPU list such as '1', '0,1' or '0-3'; '': any core (a core the process may not use: refused at start-up)
    cpu_affinity: ''
    # Lock the process memory at start-up (mlockall), so no page of it is swapped out or faulted in again during the ticks (refused: one warning)
    lock_memory: false
