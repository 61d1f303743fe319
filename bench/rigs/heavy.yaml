# Benchmark rig "heavy": a heavy machine with strong friction: inertia 1 kg m^2 with the
# paper's motor, viscous friction 0.3 N m s/rad, Coulomb friction 8 N m breaking away at 10 N m
# (Stribeck velocity 0.5 rad/s), one period of command delay.
/**/motor_sim:
  ros__parameters:
    inertia: 1.0
    viscous_friction: 0.3
    coulomb_friction: 8.0
    breakaway_friction: 10.0
    stribeck_velocity: 0.5
    command_delay: 1
