# Benchmark rig "worn": a light, sticky, laggy drive whose ITAE optimum lies far outside the
# paper's gain box (bench_ga.py --config bench/rigs/worn.yaml with opened --bounds).
/**/motor_sim:
  ros__parameters:
    inertia: 1.0
    viscous_friction: 0.3
    coulomb_friction: 8.0
    breakaway_friction: 10.0
    command_delay: 2
    velocity_noise_std: 0.05
