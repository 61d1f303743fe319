# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The rclpy side that the nodes and tools share; the core (:mod:`dcmotor_ros.core`) knows no ROS.

- :mod:`.params`: ROS parameters declared from the core's parameter dataclasses, validated and
  applied atomically;
- :mod:`.qos`: the QoS profiles of every topic, in one place;
- :mod:`.runtime`: executor choice and the spin loop of every node's ``main``;
- :mod:`.polled`: subscriptions a node reads at its own pace, not through the executor (the
  real-time simulator's commands; the bag recorder's takes);
- :mod:`.diagnostics`: ``diagnostic_msgs`` status built from plain values;
- :mod:`.client`: a synchronous client for other nodes' parameters and services (tests, the
  tuner).
"""
