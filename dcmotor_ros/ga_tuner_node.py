# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``ga_tuner`` node: GA tuning of the pid_controller through its parameter services.

A thin shell over :mod:`dcmotor_ros.hil`: it declares its parameters from
:data:`~dcmotor_ros.hil.settings.SCHEMA` through a
:class:`~dcmotor_ros.ros.params.ParameterBinding`, runs a
:class:`~dcmotor_ros.hil.tuning.TuningJob` in a worker thread while the executor serves the
service clients, and publishes its state (``ga_tuner: tuning``) on ``ga_tuner/progress`` and
``/diagnostics``.  With ``autostart`` true it runs one tuning and exits (0 done, 130
interrupted, 1 or 2 failed); with ``autostart`` false it stays up and serves ``~/start`` and
``~/cancel`` (std_srvs/Trigger).  Services, exit codes and parameters: docs/ga_tuner.md.
"""

import signal
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from dcmotor_ros.blas import limit_blas_threads
from dcmotor_ros.core.errors import CheckpointError, ConfigError, IdentificationError
from dcmotor_ros.hil import settings as st
from dcmotor_ros.hil.errors import (Cancelled, Interrupted, NotAController, NoValidEvaluation,
                                    RigMissing)
from dcmotor_ros.ros import diagnostics
from dcmotor_ros.ros.lifetime import on_stop_signal, STOP_SIGNALS
from dcmotor_ros.ros.params import ParameterBinding, ScreenedParameters
from dcmotor_ros.ros.qos import DIAGNOSTICS_QOS, PROGRESS_QOS
from dcmotor_ros.ros.runtime import BetweenTurns, configure_middleware, spin_once

__all__ = ['GaTuner', 'main', 'TASK']

#: Seconds the job has to stop (restore the rigs, close the bag) when the node shuts down.
SHUTDOWN_TIMEOUT = 30.0
#: Seconds between two notices while the node waits for its job.
NOTICE = 5.0
#: Period of the tuner's /diagnostics status, s (and at every generation and state change).
DIAGNOSTICS_PERIOD = 1.0
#: The diagnostic task of the node (status ``ga_tuner: tuning``).
TASK = 'tuning'


class GaTuner(ScreenedParameters, Node):
    """GA tuning job as a node: parameters in, progress and result files out."""

    def __init__(self, stop: threading.Event | None = None) -> None:
        super().__init__('ga_tuner')
        self._params = ParameterBinding(self, [st.SCHEMA])
        self.add_on_set_parameters_callback(self._refuse_while_running)
        self.progress_pub = self.create_publisher(DiagnosticStatus, 'ga_tuner/progress',
                                                  PROGRESS_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, diagnostics.TOPIC,
                                               DIAGNOSTICS_QOS)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/cancel', self._on_cancel)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_state)
        self.stop = stop or threading.Event()
        self.cancel = threading.Event()
        self.done = threading.Event()
        self.exit_code = 0
        self.result = None
        self.runs = 0
        self.pool = None
        self.recorder_node = None
        #: What the job thread destroys runs here, between two turns of the main loop.
        self.between_turns = BetweenTurns()
        self.worker: threading.Thread | None = None
        self._lock = threading.Lock()
        self._state = {'level': diagnostics.OK, 'message': 'idle', 'values': {'stage': 'idle'}}

    @property
    def settings(self) -> st.TunerSettings:
        """Return the settings now in force (the parameters)."""
        return self._params[st.SCHEMA]

    @property
    def running(self) -> bool:
        """Return whether a tuning run is in flight."""
        return self.worker is not None and self.worker.is_alive()

    def start(self) -> str | None:
        """Start a run with the parameters now in force; return why not, or None."""
        with self._lock:
            if self.running:
                return (f'a tuning is in flight (run {self.runs}); call ~/cancel or wait for '
                        'its end')
            if self.stop.is_set():
                return 'the node is shutting down'
            self.runs += 1
            self.cancel.clear()
            self.done.clear()
            self.worker = threading.Thread(target=self._work, args=(self.settings,),
                                           name='ga_tuner_job', daemon=True)
            self._set_state(diagnostics.OK, f'run {self.runs}: starting',
                            {'stage': 'starting', 'run': self.runs})
            self.worker.start()
        return None

    # -- the services and the parameter guard ---------------------------------------------------

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        reason = self.start()
        response.success = reason is None
        response.message = reason or (f'run {self.runs} started: mode {self.settings.mode}, '
                                      f'results in {self.settings.output_dir}')
        return response

    def _on_cancel(self, request: Trigger.Request,
                   response: Trigger.Response) -> Trigger.Response:
        if not self.running:
            response.success, response.message = False, 'no tuning in flight'
        else:
            self.cancel.set()
            self._set_state(diagnostics.OK, f'run {self.runs}: cancelling after the '
                            'evaluations in flight', {'stage': 'cancelling', 'run': self.runs})
            response.success = True
            response.message = (f'run {self.runs}: cancelling; it ends after the evaluations '
                                'in flight, with the outputs of what was done')
        return response

    def _refuse_while_running(self, params: list) -> SetParametersResult:
        if self.running:
            return SetParametersResult(
                successful=False, reason=f'rejected: a tuning is in flight (run {self.runs}); '
                'parameters are writable while the ga_tuner is idle (nothing changed)')
        return SetParametersResult(successful=True)

    # -- the job --------------------------------------------------------------------------------

    def _log(self, text: str) -> None:
        self.get_logger().info(text)

    def _work(self, s: st.TunerSettings) -> None:
        from dcmotor_ros.hil.tuning import TuningJob, resume_advice, resumed_settings
        started = time.time()
        self.result = None
        code, level, message = 1, diagnostics.ERROR, 'failed'
        before = self._entities()
        try:
            if s.resume:  # the rigs must run the checkpoint's setpoint and horizon
                s = resumed_settings(s)[0]
            plant = controller = None
            if s.mode != 'model':
                self.pool = self._rigs(s)
                plant, controller = self._model_of(self.pool.runners[0])
            job = TuningJob(s, self.pool, plant=plant, controller=controller, log=self._log,
                            progress=self._publish_progress, stop=self.stop, cancel=self.cancel)
            self.result = job.run()
            stage = 'cancelled' if self.result['stop_reason'] == 'cancelled' else 'done'
            self._publish_progress({'stage': stage, 'generation': self.result['generations'],
                                    'evaluations': self.result['evaluations'],
                                    'best': self.result['cost'],
                                    'best_gains': list(self.result['gains'].values()),
                                    'eta_s': 0.0, 'counts': self.result['evaluation_counts'],
                                    'output_dir': s.output_dir})
            # Let the subscribers (``dcmotor hil``'s progress bar) have it before we exit.
            self.progress_pub.wait_for_all_acked(Duration(seconds=2))
            # A run cancelled after its first generation ended early all the same: WARN.
            code, level = 0, diagnostics.WARN if stage == 'cancelled' else diagnostics.OK
            message = f'{stage}; results in {s.output_dir}'
        except Cancelled as exc:
            self.get_logger().warning(str(exc))
            code, level, message = 0, diagnostics.WARN, str(exc)
        except Interrupted:
            message = 'interrupted: the bag is closed; ' + resume_advice(
                s.mode, s.checkpoint, started, s.resume, lambda path: f'resume:={path}')
            self.get_logger().warning(message)
            code, level = 130, diagnostics.WARN
        except (RigMissing, NotAController, NoValidEvaluation, IdentificationError) as exc:
            # The work failed (exit code 1); a bad setting is refused below (exit code 2).
            self.get_logger().error(str(exc))
            code, message = 1, str(exc)
        except (ConfigError, CheckpointError, ValueError) as exc:
            self.get_logger().error(str(exc))
            code, message = 2, str(exc)
        finally:
            if self.pool is not None:
                # The controllers get back what they had, unless the tuned gains were applied.
                if not (self.result or {}).get('applied'):
                    for problem in self.pool.restore():
                        self.get_logger().warning(problem)
                self.pool.close()
                self.pool = None
            if self.recorder_node is not None:
                self.recorder_node.destroy_node()
                self.recorder_node = None
            # Between two turns of the main thread's executor (destroyed under a turn, an
            # entity can end the process).
            self.between_turns.call(lambda: self._destroy_entities_since(before))
            self.exit_code = code
            self._set_state(level, f'run {self.runs}: {message}; idle',
                            {'stage': 'idle', 'run': self.runs, 'exit_code': code})
            self.done.set()

    def _entities(self) -> dict[str, set]:
        return {'client': set(self.clients), 'publisher': set(self.publishers),
                'subscription': set(self.subscriptions)}

    def _destroy_entities_since(self, before: dict[str, set]) -> None:
        """Destroy the clients, publishers and subscriptions a run's rig runners created."""
        for kind, now in self._entities().items():
            for entity in now - before[kind]:
                getattr(self, f'destroy_{kind}')(entity)

    def _rigs(self, s: st.TunerSettings):
        from dcmotor_ros.core.simulate import Scenario
        from dcmotor_ros.hil.pool import RigPool
        from dcmotor_ros.hil.runner import RigRunner
        from dcmotor_ros.hil.safety import Safety
        self.recorder_node = rclpy.create_node('ga_tuner_recorder', context=self.context,
                                               start_parameter_services=False)
        scenario = Scenario(setpoint=s.setpoint, horizon=s.horizon)
        runners = [RigRunner(self, self.recorder_node, rig, s.simulator, s.controller, scenario,
                             s.objective(), wait_timeout=s.wait_timeout,
                             stop=self.stop, log=self._log, safety=Safety.from_settings(s),
                             read_plant=s.mode == 'hybrid') for rig in s.rigs]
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
        return RigPool(runners, s.max_retries, self.stop, self._log, cancel=self.cancel)

    def _model_of(self, runner):
        """
        Read the controller the rig runs, and (hybrid mode only) the simulator's plant.

        In ``hil`` mode the model (results.json's ``model_cost``) is the nominal plant: the
        runner never reads a rig's physical parameters unless ``hybrid`` needs them.
        """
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
        """Say one progress entry of the job on ``ga_tuner/progress`` and ``/diagnostics``."""
        stage = e.get('stage', 'ga')
        message = {'ga': f'generation {e.get("generation")}',
                   'hybrid': 'hybrid: re-scored on the live loop',
                   'done': f'done; results in {e.get("output_dir", "")}',
                   'cancelled': f'cancelled; results of what was done in '
                                f'{e.get("output_dir", "")}'}.get(stage, stage)
        gains = e.get('best_gains') or []
        values = {'stage': stage, 'run': self.runs, 'generation': e.get('generation'),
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
        # Six digits, as the log line and ``dcmotor hil``'s progress line show them.
        values = {k: f'{v:.6g}' if isinstance(v, float) else v for k, v in values.items()}
        status = self._set_state(diagnostics.OK, message, values)
        try:
            self.progress_pub.publish(status)
        except Exception:  # noqa: BLE001 - the context may be shutting down
            pass

    def _set_state(self, level: bytes, message: str, values: dict) -> DiagnosticStatus:
        """Keep the node's state and say it on ``/diagnostics``; return the status."""
        self._state = {'level': level, 'message': message, 'values': values}
        return self._publish_state()

    def _publish_state(self) -> DiagnosticStatus:
        state = self._state
        status = diagnostics.status(diagnostics.status_name(self.get_name(), TASK),
                                    state['level'], state['message'], state['values'],
                                    ','.join(self.settings.rigs))
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self._pub_diag.publish(msg)
        except Exception:  # noqa: BLE001 - the context may be shutting down
            pass
        return status

    def shutdown(self) -> None:
        """Stop the job (if running) and wait for it to close the bag (saying so, bounded)."""
        self.stop.set()
        t0 = time.monotonic()
        while self.running and time.monotonic() - t0 < SHUTDOWN_TIMEOUT:
            self.worker.join(timeout=NOTICE)
            if self.worker.is_alive():
                self.get_logger().warning(
                    f'waiting for the job to restore the rigs and close the bag '
                    f'({time.monotonic() - t0:.0f} s of {SHUTDOWN_TIMEOUT:g} s)')


def main(args=None):
    """
    Run the ga_tuner until its job ends (``autostart``) or a signal; return the exit code.

    SIGINT, SIGTERM and SIGHUP stop the job gracefully (the context stays up so the rigs'
    current loops are restored and the bag is closed); a second signal ends the process at
    once.  Started by ``dcmotor hil``, it also stops when that process dies (see
    :mod:`dcmotor_ros.ros.lifetime`).
    """
    configure_middleware()
    limit_blas_threads()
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
    autostart = True
    try:
        try:
            node = GaTuner(stop)
        except ConfigError as exc:
            print(f'ga_tuner: error: {exc}', file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        autostart = node.settings.autostart
        if autostart:
            node.start()
            finished = node.done
        else:
            node.get_logger().info('idle: call ~/start to run a tuning, ~/cancel to end it')
            finished = stop
        node.between_turns.spinning(True)
        try:
            while not finished.is_set():
                spin_once(executor, 0.1)
                node.between_turns.run_pending()
        finally:
            node.between_turns.spinning(False)
        # Idle, a signal ends the node cleanly (0); a run it interrupts says so (130).
        autostart = autostart or node.running
        code = node.exit_code if autostart else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        if node is not None:
            node.shutdown()
            if autostart and node.done.is_set():
                code = node.exit_code
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
