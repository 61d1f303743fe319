# ga_tuner parameters. Load with `ros2 run dcmotor_ros ga_tuner --ros-args --params-file config/ga_tuner.yaml`.
'/**/ga_tuner':
  ros__parameters:
    # Objective: a metric (abs_error, abs_error_paper, iae, ise, itae, itae_paper, itse, itse_paper, overshoot, peak, peak_overshoot, peak_overshoot_paper, peak_time, rise_time, settling_time, squared_error, squared_error_paper, steady_state_error, effort) or a weighted sum such as itae+10*overshoot, on the tacho-measured velocity
    fitness: 'itae'
    # Standard deviation of the white noise of the measured velocity the objective scores: a sustained oscillation must swing more than 9 times it, so that noise is not taken for a limit cycle; calibrated mode: the velocity noise identified replaces it [rad/s]
    measurement_noise_std: 0.0
    # GA profile: 'default' (differential variation, one-to-one survival, polish) or 'matlab' (MATLAB ga as the paper ran it)
    profile: 'default'
    # The live GA (mode hil, every individual scored on the live loop): individuals per generation
    population_size: 10
    # The live GA: maximum generations (default profile: the budget is population_size x max_generations live runs)
    max_generations: 5
    # The GA on a model (modes model, hybrid, calibrated): individuals per generation; a model evaluation costs about a millisecond, not a live run
    model_population_size: 50
    # The GA on a model: maximum generations (the budget of dcmotor tune: 50 x 150 model evaluations)
    model_generations: 150
    # Stall window: when the best cost changed by <= 1e-6 (relative, averaged) over this many generations, the matlab profile stops and the default profile starts its polish
    stall_generations: 50
    # Seed of the GA random generator
    seed: 0
    # The GA on a model (modes model, hybrid, calibrated): smallest phase margin of the velocity loop on the model; gains with a smaller one are penalized like a violated constraint; 0: off; mode hil (no model) refuses a value > 0 [deg]
    min_phase_margin: 0.0
    # Gene ranges [low, high] (parameters bounds.kp ... bounds.wd)
    bounds:
      # Range [low, high] of kp [V/V]
      kp: [0.0, 10.0]
      # Range [low, high] of ki [1/s]
      ki: [0.0, 100.0]
      # Range [low, high] of kd [s]
      kd: [0.0, 10.0]
      # Range [low, high] of wd (> 0) [rad/s]
      wd: [1.0, 50.0]
    # Velocity setpoint step of every evaluation [rad/s]
    setpoint: 36.652
    # Recorded (simulated) time of every evaluation [s]
    horizon: 2.0
    # 'model': GA on the in-process batch model; 'hil': every individual scored on the live loop; 'hybrid': GA on the model read from the simulator's parameters, the final top k re-scored on the live loop, best HIL score wins; 'calibrated': identification experiments on the live loop, GA on the identified model, the top k verified live, re-identified while the model-vs-live gap exceeds calibration_tolerance (never reads the simulator's parameters)
    mode: 'hil'
    # Hybrid and calibrated modes: distinct best individuals of the model verified on the live loop (per calibration round)
    hybrid_top_k: 3
    # Calibrated mode: largest relative gap |live - model| / model of the best verified gains that ends the calibration
    calibration_tolerance: 0.02
    # Calibrated mode: re-identifications (with the verification recordings added) after the first round, at most
    calibration_rounds: 3
    # Calibrated mode: when the best gains of the GA on the identified model sit on an upper bound of kp, ki or kd or on the lower bound of wd, widen that bound 4 x (within the controller's own limits) and tune the model again, up to 6 times (a model run costs seconds, not live runs); false: the bounds as given
    widen_bounds: true
    # Calibrated mode: the identification experiments, setpoint steps as fractions of setpoint (one recording each, with the safe gains, over horizon)
    calibration_steps: [1.0, -1.0, 0.25, -0.25, 0.02, -0.01]
    # Controller node, inside each rig namespace
    controller: '/pid_controller'
    # Simulator node, inside each rig namespace
    simulator: '/motor_sim'
    # Rig namespaces (a motor_sim + pid_controller pair each); individuals are evaluated concurrently, one per rig
    rigs: ['/']
    # rosbag2 directory to create (default: '<output_dir>/bag')
    bag_path: ''
    # Bag storage: 'mcap' (Jazzy's default) or 'sqlite3'
    storage: 'mcap'
    # Directory of results.json, pid_controller.yaml, report.md, PNGs, the checkpoint and the bag
    output_dir: 'ga_tuner_results'
    # At the end, set the best gains on every rig's controller
    apply_best: false
    # Checkpoint to continue (its settings are used)
    resume: ''
    # Retries of an evaluation whose recording has gaps or whose rig died, before it is marked failed (penalized)
    max_retries: 3
    # Give up when a rig's nodes are missing for this long [s]
    wait_timeout: 30.0
    # Safety supervisor: a measured |current| above this aborts the evaluation (safe gains and setpoint 0 at once, penalized); <= 0: 3 x the controller's current_limit [A]
    abort_current: 0.0
    # Safety supervisor: a measured |velocity| above this aborts the evaluation; <= 0: max(3 |setpoint|, |setpoint| + 10 rad/s) [rad/s]
    abort_velocity: 0.0
    # Gains 'kp, ki, kd, wd' set on an abort and for rest by control; '': the controller's gains when the tuner first sees it
    safe_gains: ''
    # At rest: |velocity| within this (rest by control, and the two ticks before every step); 4 steps of a 10-bit tacho ADC over +-183 rad/s [rad/s]
    rest_velocity_tolerance: 1.5
    # At rest: |current| within this [A]
    rest_current_tolerance: 10.0
    # Rest by control (a rig without ~/reset): the loop must stay within the rest tolerances this long (simulation time) [s]
    rest_settle_time: 0.05
    # Rest by control: give the attempt up (retried) when the loop is not at rest after this much simulation time [s]
    rest_timeout: 10.0
    # true: run one tuning at start-up and exit when it ends; false: stay up idle, run a tuning on each ~/start call
    autostart: true
