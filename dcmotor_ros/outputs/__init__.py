# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
What the commands and the ga_tuner write: one module per kind of output.

* :mod:`.files` -- JSON documents (``results.json``, ``result.json``) and the
  ``pid_controller.yaml`` parameter file;
* :mod:`.plots` -- the figures (``response.png``, ``convergence.png``, ``model_vs_hil.png``, ...);
* :mod:`.hil_report` -- ``report.md`` and the figures of a ga_tuner run;
* :mod:`.reproduce_report` -- ``report.md`` of ``dcmotor reproduce`` (the paper's Table 4).

The outputs take values (results, responses, recordings) and know nothing of ROS: they import
only :mod:`dcmotor_ros.core`.
"""
