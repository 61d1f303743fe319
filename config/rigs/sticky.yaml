# Rig "sticky": a heavier, worn machine.  A coupled load makes the inertia 1.5 x the paper's;
# dry (Coulomb) friction of 20 N m (about 3 % of the 643 N m the 523 A current limit gives) with
# a breakaway of 30 N m that falls to it over a Stribeck velocity of 0.5 rad/s, plus a little
# viscous friction; and a copper winding that heats visibly within seconds (2.7 kW of copper
# losses at 523 A: about 27 K/s at first, towards +135 K), raising Ra by 0.393 %/K.
/**/motor_sim:  # any namespace (the rigs of dcmotor hil are /rig0, /rig1, ...)
  ros__parameters:
    inertia: 2.91
    viscous_friction: 0.5
    coulomb_friction: 20.0
    breakaway_friction: 30.0
    stribeck_velocity: 0.5
    resistance_temperature_coefficient: 0.00393
    thermal_resistance: 0.05
    thermal_time_constant: 5.0
    ambient_temperature: 25.0
