# Benchmark rig "light": a small, fast drive: 1/40 of the paper's inertia (0.0485 kg m^2), no
# friction, one period of command delay.  Its mechanical time constants are short against the
# tacho's 25 ms lag, so the optimum gains sit far inside any box that fits it.
/**/motor_sim:
  ros__parameters:
    inertia: 0.0485
    command_delay: 1
