# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The core's parameter-file reader against rcl itself: the same file, the same node, the same answer.

Each case is a file text; a real rclpy node (in its own context, its namespace and
``--params-file`` on its command line, declaring whatever the file gives it) reports the
parameters rcl gave it, and :func:`~dcmotor_ros.core.config.read_params_file` must give the
same for the same node name and namespace.  A file rcl refuses must be refused by the core too.
"""

import pytest
from rclpy.parameter_client import AsyncParameterClient
from dcmotor_ros.testing.nodes import NodeProcess, Probe

from dcmotor_ros.core.config import ControllerParams, field_specs, read_params_file, replace, \
    ROS_KEYS
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.outputs.files import write_params_file
from dcmotor_ros.ros.session import Session

pytestmark = pytest.mark.ros

NAMESPACES = ('/', '/rig0', '/a/b')


def sections(*names: str) -> str:
    """Return a file with one section per name; section i sets ``kp: i`` and ``s<i>: i``."""
    return ''.join(f"'{name}':\n  ros__parameters:\n    kp: {i}.0\n    s{i}: {i}\n"
                   for i, name in enumerate(names, 1))


CASES = {
    'bare name': sections('pid_controller'),
    'root name': sections('/pid_controller'),
    'any namespace': sections('/**/pid_controller'),
    'any namespace, relative': sections('**/pid_controller'),
    'one namespace': sections('/rig0/pid_controller'),
    'one namespace, relative': sections('rig0/pid_controller'),
    'two levels': sections('/a/b/pid_controller'),
    'every node': sections('/**'),
    'any node of the root': sections('/*'),
    'any node of rig0': sections('/rig0/*'),
    'any node anywhere': sections('/**/*'),
    'other node': sections('/**/motor_sim', 'motor_sim'),
    'nested namespace': '/rig0:\n  pid_controller:\n    ros__parameters: {kp: 1.0}\n',
    'nested relative': 'a:\n  b:\n    pid_controller:\n      ros__parameters: {kp: 1.0}\n',
    'nested wildcard': "'/**':\n  pid_controller:\n    ros__parameters: {kp: 1.0}\n",
    'nested parameters': (sections('/**') + '/**/pid_controller:\n  ros__parameters:\n'
                          '    bounds: {kp: [0.0, 1.0], wd: [1.0, 2.0]}\n'),
    'specific first, wildcard later': sections('/**/pid_controller', '/**'),
    'wildcard first, specific later': sections('/**', '/**/pid_controller'),
    'three that apply in rig0': sections('/**', '/rig0/pid_controller', '/**/pid_controller'),
    'bare, rooted, bare again': sections('pid_controller', '/pid_controller',
                                         'pid_controller'),
    'namespace spelled twice': sections('/rig0/pid_controller', '/**',
                                        '/rig0/pid_controller'),
    'one key written twice': "pid_controller:\n  ros__parameters: {kp: 1.0, s1: 1}\n"
                             "'/**':\n  ros__parameters: {kp: 2.0}\n"
                             "pid_controller:\n  ros__parameters: {kp: 3.0, s3: 3}\n",
    'star namespace': sections('/*/pid_controller'),
    'globstar inside a namespace': sections('/a/**/pid_controller'),
    'star inside a namespace': sections('/a/*/b/pid_controller'),
    'two globstars': sections('/**/**'),
    'globstar node name': sections('/rig0/**'),
    'globstar alone, relative': sections('**'),
    'any two levels': sections('*/*'),
    'two rigs': sections('/rig0/pid_controller', '/a/b/pid_controller', '/rig1/pid_controller'),
}

REFUSED = {
    'star inside a name': sections('/**/pid_*'),
    'three stars': sections('/rig0/***/pid_controller'),
    'name starting with a digit': sections('/1rig/pid_controller'),
    'empty token': sections('/rig0//pid_controller'),
    'trailing slash': sections('/rig0/'),
    'tilde': sections('~/pid_controller'),
}


def rcl_parameters(tmp_path, text: str, namespace: str) -> dict:
    """Start ``pid_controller`` in ``namespace`` with the file and return what rcl gave it."""
    path = tmp_path / 'params.yaml'
    path.write_text(text, encoding='utf-8')
    with Session() as session:
        node = session.add_node(
            'pid_controller', spun=False, namespace=namespace, use_global_arguments=False,
            cli_args=['--ros-args', '--params-file', str(path)],
            automatically_declare_parameters_from_overrides=True)
        names = [n for n in node.list_parameters([], 0).names if n not in ROS_KEYS]
        return {n: node.get_parameter(n).value for n in names}


@pytest.mark.parametrize('namespace', NAMESPACES)
@pytest.mark.parametrize('case', CASES)
def test_core_reader_gives_what_rcl_gives(tmp_path, case, namespace):
    text = CASES[case]
    expected = rcl_parameters(tmp_path, text, namespace)
    path = tmp_path / 'core.yaml'
    path.write_text(text, encoding='utf-8')
    assert read_params_file(path, 'pid_controller', namespace=namespace) == expected


def test_the_table_is_not_trivial(tmp_path):
    # The cases separate the rules: some give nothing, some differ between namespaces, and the
    # order of sections decides (the wildcard written last wins over the node's own section).
    got = {ns: rcl_parameters(tmp_path, CASES['bare name'], ns) for ns in NAMESPACES}
    assert got == {'/': {'kp': 1.0, 's1': 1}, '/rig0': {}, '/a/b': {}}
    assert rcl_parameters(tmp_path, CASES['specific first, wildcard later'], '/rig0')['kp'] == 2.0
    assert rcl_parameters(tmp_path, CASES['wildcard first, specific later'], '/rig0')['kp'] == 2.0


@pytest.mark.parametrize('case', REFUSED)
def test_names_rcl_refuses_are_refused(tmp_path, case):
    with pytest.raises(RuntimeError, match='parse params file'):
        rcl_parameters(tmp_path, REFUSED[case], '/rig0')
    path = tmp_path / 'core.yaml'
    path.write_text(REFUSED[case], encoding='utf-8')
    with pytest.raises(ConfigError, match='not a valid node name key'):
        read_params_file(path, 'pid_controller', namespace='/rig0')


# -- the files a tuning writes, on the real controller --------------------------------------

def test_tuned_files_apply_in_any_namespace_and_load_onto_a_running_node(tmp_path, ros_env):
    names = list(field_specs(ControllerParams))
    tuned = replace(ControllerParams(), kp=1.5, ki=2.5, kd=0.5, wd=3.0, rate_hz=500.0)
    start = write_params_file(tmp_path / 'pid_controller.yaml', tuned)
    # What `dcmotor --config` reads for this rig is what the node gets.
    core = read_params_file(start, 'pid_controller', namespace='/rig5')
    assert core == {n: getattr(tuned, n) for n in names}
    retuned = replace(tuned, kp=4.0, wd=6.0, rate_hz=2000.0)
    safe = write_params_file(tmp_path / 'pid_controller.load.yaml', retuned, load_safe=True)
    assert 'rate_hz' not in read_params_file(safe, 'pid_controller', namespace='/rig5')
    node = NodeProcess('pid_controller', ros_env, ['-r', '__ns:=/rig5', '--params-file', start])
    try:
        with Probe('params_probe') as probe:
            client = probe.client('/rig5/pid_controller')
            assert client.get_parameters(names) == core
            # ros2 param load: every parameter of the file, one set_parameters call.
            params = AsyncParameterClient(probe.node, '/rig5/pid_controller')
            for path, refused in ((start, {'rate_hz'}), (safe, set())):
                future = params.load_parameter_file(str(path))
                probe.executor.spin_until_future_complete(future, 30.0)
                results = future.result().results
                loaded = [n for n in names if n in read_params_file(path, 'pid_controller',
                                                                    namespace='/rig5')]
                assert {n for n, r in zip(loaded, results) if not r.successful} == refused
            got = client.get_parameters(names)
            assert got == {**{n: getattr(retuned, n) for n in names}, 'rate_hz': 500.0}
    finally:
        node.close()
