# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``ga_tuner`` node: GA tuning of the pid_controller through its parameter services.

A thin shell over :mod:`dcmotor_ros.hil`: it declares the parameters of
:data:`~dcmotor_ros.hil.settings.PARAMETERS`, waits for the rigs, runs the
:class:`~dcmotor_ros.hil.tuning.TuningJob` in a worker thread while the executor serves the
service clients, publishes ``ga_tuner/progress`` (diagnostic_msgs/DiagnosticStatus) once per
generation, and exits when the job is done (code 0), interrupted by SIGINT, SIGTERM or SIGHUP
(the bag is closed, the checkpoint kept; code 130), or failed (missing rig, not a controller, bad
parameter: one clear line, code 1 or 2).
"""

import signal
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from dcmotor_ros.core.config import ROS_KEYS
from dcmotor_ros.core.errors import CheckpointError, ConfigError
from dcmotor_ros.hil import settings as st
from dcmotor_ros.hil.errors import Interrupted, NotAController, RigMissing
from dcmotor_ros.ros.lifetime import on_stop_signal, STOP_SIGNALS
from dcmotor_ros.ros.qos import PROGRESS_QOS
from dcmotor_ros.ros.runtime import configure_middleware

#: Seconds the job has to stop (restore the rigs, close the bag) when the node shuts down.
SHUTDOWN_TIMEOUT = 30.0
#: Seconds between two notices while the node waits for its job.
NOTICE = 5.0


class GaTuner(Node):
    """GA tuning job as a node: parameters in, progress and result files out."""

    def __init__(self, stop: threading.Event | None = None) -> None:
        super().__init__('ga_tuner')
        given = getattr(self, '_parameter_overrides', {})  # start-up values (see ros.params)
        for name in given:
            if name not in st.PARAMETERS and name not in ROS_KEYS and \
                    not name.startswith('qos_overrides.'):
                raise ConfigError(f'{name}: unknown ga_tuner parameter (known: '
                                  f'{", ".join(st.PARAMETERS)})')
        values = {}
        for name, (default, unit, doc) in st.PARAMETERS.items():
            desc = ParameterDescriptor(description=doc + (f' [{unit}]' if unit else ''),
                                       read_only=True)
            try:
                values[name] = self.declare_parameter(name, default, desc).value
            except InvalidParameterTypeException as exc:
                raise ConfigError(f'{name}: must be of the type of its default '
                                  f'{default!r} ({exc})') from None
        self.settings = st.from_mapping(values)
        self.progress_pub = self.create_publisher(DiagnosticStatus, 'ga_tuner/progress',
                                                  PROGRESS_QOS)
        self.stop = stop or threading.Event()
        self.done = threading.Event()
        self.exit_code = 1
        self.result = None
        self.pool = None
        self.recorder_node = None
        self.worker = threading.Thread(target=self._work, name='ga_tuner_job', daemon=True)

    def start(self) -> None:
        """Start the job thread."""
        self.worker.start()

    # -- the job --------------------------------------------------------------------------------

    def _log(self, text: str) -> None:
        self.get_logger().info(text)

    def _work(self) -> None:
        from dcmotor_ros.hil.tuning import TuningJob, resumed_settings
        s = self.settings
        try:
            if s.resume:  # the rigs must run the checkpoint's setpoint and horizon
                s = resumed_settings(s)[0]
                self.settings = s
            plant = controller = None
            if s.mode != 'model':
                self.pool = self._rigs()
                plant, controller = self._model_of(self.pool.runners[0])
            job = TuningJob(s, self.pool, plant=plant, controller=controller, log=self._log,
                            progress=self._publish_progress, stop=self.stop)
            self.result = job.run()
            self._publish_progress({'stage': 'done', 'generation': self.result['generations'],
                                    'evaluations': self.result['evaluations'],
                                    'best': self.result['cost'],
                                    'best_gains': list(self.result['gains'].values()),
                                    'eta_s': 0.0, 'counts': self.result['evaluation_counts'],
                                    'output_dir': s.output_dir})
            # Let the subscribers (``dcmotor hil``'s progress bar) have it before we exit.
            self.progress_pub.wait_for_all_acked(Duration(seconds=2))
            self.exit_code = 0
        except Interrupted:
            self.get_logger().warning(
                f'interrupted: the bag is closed and {s.checkpoint} holds the last complete '
                f'generation; continue with resume:={s.checkpoint}')
            self.exit_code = 130
        except (RigMissing, NotAController) as exc:
            self.get_logger().error(str(exc))
            self.exit_code = 1
        except (ConfigError, CheckpointError, ValueError) as exc:
            self.get_logger().error(str(exc))
            self.exit_code = 2
        finally:
            if self.pool is not None:
                self.pool.close()
            self.done.set()

    def _rigs(self):
        from dcmotor_ros.core.objective import Objective
        from dcmotor_ros.core.simulate import Scenario
        from dcmotor_ros.hil.pool import RigPool
        from dcmotor_ros.hil.runner import RigRunner
        s = self.settings
        self.recorder_node = rclpy.create_node('ga_tuner_recorder', context=self.context,
                                               start_parameter_services=False)
        scenario = Scenario(setpoint=s.setpoint, horizon=s.horizon)
        runners = [RigRunner(self, self.recorder_node, rig, s.simulator, s.controller, scenario,
                             Objective.parse(s.fitness), wait_timeout=s.wait_timeout,
                             stop=self.stop, log=self._log) for rig in s.rigs]
        errors = []

        def ready(r):
            try:
                r.wait_ready(self.stop)
            except BaseException as exc:  # noqa: BLE001 - reported below
                errors.append(exc)

        threads = [threading.Thread(target=ready, args=(r,)) for r in runners]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        if errors:
            for r in runners:
                r.close()
            raise errors[0]
        self._log(f'rigs ready: {", ".join(r.rig for r in runners)}')
        return RigPool(runners, s.max_retries, self.stop, self._log)

    def _model_of(self, runner):
        """Read the plant and controller the rig runs, so the model is the same loop."""
        from dcmotor_ros.core import config as cfg
        plant, ctrl = runner.read_config()
        try:
            return (cfg.from_mapping(cfg.PlantParams, plant, runner.simulator),
                    cfg.from_mapping(cfg.ControllerParams, ctrl, runner.controller))
        except ConfigError as exc:
            self.get_logger().warning(f'cannot read the rig\'s parameters ({exc}); the model '
                                      'uses the defaults')
            return None, None

    # -- progress -------------------------------------------------------------------------------

    def _publish_progress(self, e: dict) -> None:
        msg = DiagnosticStatus(level=DiagnosticStatus.OK, name='ga_tuner/progress',
                               hardware_id=','.join(self.settings.rigs))
        stage = e.get('stage', 'ga')
        msg.message = {'ga': f'generation {e.get("generation")}',
                       'hybrid': 'hybrid: re-scored on the live loop',
                       'done': f'done; results in {e.get("output_dir", "")}'}.get(stage, stage)
        gains = e.get('best_gains') or []
        values = {'stage': stage, 'generation': e.get('generation'),
                  'evaluations': e.get('evaluations'),
                  'expected_evaluations': e.get('expected_evaluations', e.get('evaluations')),
                  'best_cost': e.get('best'),
                  'best_gains': ','.join(f'{g:.6g}' for g in gains), 'eta_s': e.get('eta_s')}
        for name, g in zip(('kp', 'ki', 'kd', 'wd'), gains):
            values[name] = g
        for key, v in (e.get('counts') or {}).items():
            values[key] = v
        if 'output_dir' in e:
            values['output_dir'] = e['output_dir']
        msg.values = [KeyValue(key=k, value=(f'{v:.6g}' if isinstance(v, float) else str(v)))
                      for k, v in values.items()]
        try:
            self.progress_pub.publish(msg)
        except Exception:  # noqa: BLE001 - the context may be shutting down
            pass

    def shutdown(self) -> None:
        """Stop the job (if running) and wait for it to close the bag (saying so, bounded)."""
        self.stop.set()
        t0 = time.monotonic()
        while self.worker.is_alive() and time.monotonic() - t0 < SHUTDOWN_TIMEOUT:
            self.worker.join(timeout=NOTICE)
            if self.worker.is_alive():
                self.get_logger().warning(
                    f'waiting for the job to restore the rigs and close the bag '
                    f'({time.monotonic() - t0:.0f} s of {SHUTDOWN_TIMEOUT:g} s)')
        if self.recorder_node is not None:
            self.recorder_node.destroy_node()


def main(args=None):
    """
    Run the ga_tuner until its job ends; return the job's exit code.

    SIGINT, SIGTERM and SIGHUP stop the job gracefully (the context stays up so the rigs'
    current loops are restored and the bag is closed); a second signal ends the process at
    once.  Started by ``dcmotor hil``, it also stops when that process dies (see
    :mod:`dcmotor_ros.ros.lifetime`).
    """
    configure_middleware()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def on_signal(signum, frame):
        on_stop_signal()
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    for sig in STOP_SIGNALS:
        signal.signal(sig, on_signal)
    node = None
    code = 1
    try:
        try:
            node = GaTuner(stop)
        except ConfigError as exc:
            print(f'ga_tuner: error: {exc}', file=sys.stderr)
            return 2
        node.start()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not node.done.is_set():
            executor.spin_once(timeout_sec=0.1)
        code = node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        if node is not None:
            node.shutdown()
            code = node.exit_code if node.done.is_set() else code
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
