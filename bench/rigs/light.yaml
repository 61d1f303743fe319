# Benchmark rig "light": the paper's drive with a 40 x lighter rotor and no friction at all
# (bench_ga.py --config bench/rigs/light.yaml with opened --bounds).
/**/motor_sim:
  ros__parameters:
    inertia: 0.05
    viscous_friction: 0.0
    coulomb_friction: 0.0
    breakaway_friction: 0.0
