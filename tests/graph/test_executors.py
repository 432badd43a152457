"""flexlink_msgs_py.ros.executors: the executor choice and the one main() of the nodes."""

import pytest
from rclpy.executors import SingleThreadedExecutor

from flexlink_msgs_py.ros.executors import EXECUTOR_ENV, make_executor, run_node
from flexlink_msgs_py.params import ParameterError


def test_executor_choice(monkeypatch):
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        monkeypatch.delenv(EXECUTOR_ENV, raising=False)
        assert type(make_executor(context)).__name__ == 'EventsExecutor'  # rclpy's C++ one
        monkeypatch.setenv(EXECUTOR_ENV, 'single')
        assert isinstance(make_executor(context), SingleThreadedExecutor)
        monkeypatch.setenv(EXECUTOR_ENV, 'fast')
        with pytest.raises(ValueError, match=r"FLEXLINK_EXECUTOR='fast' refused: must be "
                                             r'events or single'):
            make_executor(context)
    finally:
        rclpy.shutdown(context=context)


def test_refused_start_up_is_exit_2_and_one_line_naming_the_node_and_the_file(capsys,
                                                                              tmp_path):
    gains = tmp_path / 'gains.yaml'
    gains.write_text('/**:\n  ros__parameters:\n    impedance.mass: -1.0\n')

    def factory():
        raise ParameterError('impedance.mass = -1.0 refused: must be a float > 0')

    with pytest.raises(SystemExit) as stop:
        run_node(factory, 'impedance_controller',
                 args=['node', '--ros-args', '--params-file', str(gains)])
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [f'impedance_controller: initial parameters refused (parameter file '
                     f'{gains}): impedance.mass = -1.0 refused: must be a float > 0']


def test_a_node_ends_with_the_code_its_outcome_gives():
    import rclpy.node
    ended = []

    def factory():
        return rclpy.node.Node('flexlink_executors_test')

    with pytest.raises(SystemExit) as stop:
        run_node(factory, 'test', args=['node'], outcome=lambda node: 3,
                 on_end=lambda node: ended.append(node.get_name()))
    assert stop.value.code == 3
    assert ended == ['flexlink_executors_test']
