# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The rclpy side that the nodes and tools share; the core (:mod:`dcmotor_ros.core`) knows no ROS.

- :mod:`.params`: ROS parameters declared from the core's dataclasses, validated, atomic;
- :mod:`.qos`: the QoS profiles of every topic (and ``fastdds_profiles.xml``, the package's
  Fast DDS profile);
- :mod:`.runtime`: executor choice, the spin loop of every node's ``main``, the middleware set-up;
- :mod:`.polled`: subscriptions a node reads at its own pace, not through the executor;
- :mod:`.lockstep`: the simulator's tick gate, the lockstep start;
- :mod:`.diagnostics`: ``diagnostic_msgs`` status built from plain values;
- :mod:`.client`: a synchronous client of other nodes' parameters and services;
- :mod:`.session`: an rclpy context, its nodes and one executor, for tools and tests;
- :mod:`.lifetime`: a supervised process does not outlive its supervisor.
"""
