# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
What the tests and the benchmarks share; no node, command or tuner imports it.

- :mod:`.nodes`: node processes that die with their starter, an in-process probe node, bounded
  condition waits, command floods, ``dcmotor`` from the checkout;
- :mod:`.session`: the tuner's side of a live test or benchmark in an isolated ROS domain (a
  spun node for clients and publishers, an unspun one for recorders and status readers).
"""
