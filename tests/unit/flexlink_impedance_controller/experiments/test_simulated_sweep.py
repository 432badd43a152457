"""Tests of full-scenario sweeps (``simsweep``, ``flexlink sweep --simulate``).

Small grids and short runs: each point is checked against the batch engine run the way
``flexlink batch --duration D --set NAME=VALUE`` runs it; the Dask test starts a real local
cluster on 127.0.0.1 (two worker processes) and always closes it.
"""

from concurrent.futures import CancelledError
import json

from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

from flexlink_impedance_controller.analysis.metrics import summarize
from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.runs.folder import json_ready
from flexlink_impedance_controller.experiments.simulated_sweep import (
    Axis, _dask_results, _evaluate_point, grid_points, grid_values, parse_axis, read_results,
    RESULTS_FILE, run_simsweep, _settling_time, SimSweep)
from flexlink_impedance_controller.runs.parameters import resolve_run
from flexlink_impedance_controller.experiments.simulated_sweep_linear import (
    linear_spectral_radius, point_linear_radius)
from flexlink_impedance_controller.experiments.simulated_sweep_maps import linear_boundary
from flexlink_impedance_controller.experiments import simulated_sweep_linear
from flexlink_msgs_py.params import ParameterError
from support.simulated_sweeps import DURATION, SCENARIO, serial_results, small_sweep

SCENARIO_OBJECT = load_scenario(SCENARIO)


@pytest.fixture(scope='module')
def scenario():
    return load_scenario(SCENARIO)


@pytest.fixture(scope='module')
def sweep(scenario):
    return small_sweep(scenario)


@pytest.fixture(scope='module')
def serial(sweep, tmp_path_factory):
    return serial_results(sweep, tmp_path_factory.mktemp('serial'))


def test_axis_parsing_and_grid():
    axis = parse_axis('wall.stiffness=10:1000:log')
    assert axis == Axis('wall.stiffness', 10.0, 1000.0, True)
    assert grid_values([axis], 3) == [[10.0, 100.0, 1000.0]]
    points = grid_points([Axis('impedance.stiffness', 1.0, 2.0), Axis('plant.modes', 2, 4)],
                         10)
    assert len(points) == 9  # 3 per axis: 10 points split over two axes
    assert points[1] == {'impedance.stiffness': 1.5, 'plant.modes': 2}
    assert points[3] == {'impedance.stiffness': 1.0, 'plant.modes': 3}
    assert isinstance(points[3]['plant.modes'], int)
    for text, match in (('wall.stiffness=10', 'expected NAME=LOW:HIGH'),
                        ('nope.x=1:2', 'unknown parameter'),
                        ('wall.stiffness=2:1', 'LOW < HIGH'),
                        ('wall.position=0:1:log', 'LOW > 0'),
                        ('wall.enabled=0:1', 'float or int parameter'),
                        ('wall.stiffness=a:1', 'must be numbers')):
        with pytest.raises(ParameterError, match=match):
            parse_axis(text)
    with pytest.raises(TypeError, match='axis must be a str'):
        parse_axis(3)


def test_settling_time():
    t = np.linspace(0.0, 10.0, 101)
    force = np.where(t < 4.0, 2.0, 1.0)
    assert _settling_time(t, force) == pytest.approx(4.0)
    assert _settling_time(t, np.zeros_like(t)) is None


def test_points_equal_batch_runs(scenario, serial):
    """Each point is ``flexlink batch --duration D --set NAME=VALUE ...`` of its parameters."""
    assert serial[0]['status'] == 'refused'  # K = 4: the contact check refuses the design
    assert 'free-phase gains refused' in serial[0]['reason']
    for index in (1, 3):
        record = serial[index]
        assert record['status'] == 'ok'
        sets = [f'{name}={value!r}' for name, value in record['parameters'].items()]
        result = run_batch(scenario, sets, DURATION)
        expected = json.loads(json.dumps(summarize(result.run), default=float))
        for key, value in expected.items():
            assert record[key] == value, key
        assert record['exit_code'] == result.exit_code
        assert record['peak_force_n'] == float(np.max(result.run.force))
    assert serial[3]['parameters'] == {'impedance.stiffness': 16.0, 'wall.stiffness': 400.0}


def test_resume_computes_only_missing_points(sweep, serial, tmp_path):
    """A results file cut mid-line (an interrupted sweep) is completed, not redone."""
    run_simsweep(sweep, tmp_path, workers=1)
    path = tmp_path / RESULTS_FILE
    lines = path.read_text().splitlines(keepends=True)
    kept = [lines[2], lines[0]]
    path.write_text(''.join(kept) + lines[1][:25])  # two finished points, one torn line
    computed, total = run_simsweep(sweep, tmp_path, workers=1)
    assert (computed, total) == (2, 4)
    assert read_results(tmp_path) == serial
    assert len(path.read_text().splitlines()) == 4
    # Nothing is missing any more: nothing is computed.
    assert run_simsweep(sweep, tmp_path, workers=1) == (0, 4)


def test_resume_refuses_a_different_sweep(scenario, sweep, tmp_path):
    run_simsweep(SimSweep(scenario, sweep.axes, 1, 0.5), tmp_path, workers=1)
    with pytest.raises(ParameterError, match='holds a different sweep'):
        run_simsweep(sweep, tmp_path, workers=1)


def test_every_point_carries_the_linear_verdict(sweep, serial):
    """The linear radius agrees with the design check the run made, and the map shows it."""
    for record in serial.values():
        rho = record['linear_spectral_radius']
        if record['status'] == 'refused':
            # K = 4: refused because the sampled contact loop is unstable, so rho > 1
            assert 'closed loop unstable' in record['reason'] and rho > 1.0
        else:
            assert rho < 1.0
    plane = linear_boundary(sweep, serial)
    m = 2
    assert plane.tolist() == [[serial[i + m * j]['linear_spectral_radius'] for i in range(m)]
                              for j in range(m)]
    # a wall with a damper has no linear verdict; an axis the radius does not follow, no map
    damped = resolve_run(sweep.run_scenario, ['wall.damping=0.5'], None, check_design=False,
                         with_text=False)
    assert linear_spectral_radius(damped) is None
    other = SimSweep(sweep.scenario, [parse_axis('wall.damping=0.1:1'),
                                      parse_axis('wall.stiffness=100:400')], 4, DURATION)
    assert linear_boundary(other, serial) is None


def test_cli_simulate_json_csv_maps_and_resume(tmp_path, capsys):
    output = tmp_path / 'out'
    argv = ['sweep', '--simulate', str(SCENARIO), '--axis', 'wall.stiffness=100:400',
            '--points', '2', '--duration', '0.5', '--workers', '1', '--output', str(output),
            '--json']
    assert main(argv) == 0
    captured = capsys.readouterr()
    document = json.loads(captured.out)
    expected = [{'wall.stiffness': 100.0}, {'wall.stiffness': 400.0}]
    assert [p['parameters'] for p in document['points']] == expected
    for key in ('separations', 'contact_time_s', 'final_force_n', 'max_abs_command', 'stable'):
        assert key in document['points'][1]
    assert 'points' in captured.err and 'left' in captured.err
    for name in ('sweep.json', 'points.jsonl', 'points.csv', 'maps.png'):
        assert (output / name).is_file(), name
    csv = (output / 'points.csv').read_text().splitlines()
    assert csv[0].startswith('index,wall.stiffness,status')
    assert len(csv) == 3
    assert main(['sweep', '--resume', str(output)]) == 0
    assert '0 of 2 points computed' in capsys.readouterr().out


def test_cli_bad_input_exit_2(tmp_path, capsys):
    assert main(['sweep', '--simulate', str(SCENARIO), '--axis', 'wall.stiffness=1',
                 '--output', str(tmp_path)]) == 2
    assert 'expected NAME=LOW:HIGH' in capsys.readouterr().err
    assert main(['sweep', '--resume', str(tmp_path / 'missing')]) == 2


def test_refused_value_is_recorded_not_raised(scenario, tmp_path):
    # K = 4 N/m: the controller refuses the design (its contact loop is unstable).
    sweep = SimSweep(scenario, [parse_axis('impedance.stiffness=4:16')], 2, 0.5)
    assert run_simsweep(sweep, tmp_path, workers=1) == (2, 2)
    records = read_results(tmp_path)
    assert records[0]['status'] == 'refused'
    assert 'free-phase gains refused' in records[0]['reason']
    assert records[1]['status'] == 'ok' and records[1]['exit_code'] == 0


def test_a_sweep_over_the_command_delay_equals_batch_runs(scenario, tmp_path):
    sweep = SimSweep(scenario, [parse_axis('control.delay_steps=0:1')], 2, 0.5)
    assert run_simsweep(sweep, tmp_path, workers=1) == (2, 2)
    records = read_results(tmp_path)
    assert [records[i]['parameters']['control.delay_steps'] for i in (0, 1)] == [0, 1]
    for record in records.values():
        assert record['status'] == 'ok'
        delay = record['parameters']['control.delay_steps']
        result = run_batch(scenario, [f'control.delay_steps={delay}'], 0.5)
        expected = json.loads(json.dumps(summarize(result.run), default=float))
        assert {key: record[key] for key in expected} == expected
        assert record['refused_commands'] == 0
    assert records[0]['final_force_n'] != records[1]['final_force_n'] or \
        records[0]['tracking_rms_m'] != records[1]['tracking_rms_m']


@pytest.mark.parametrize('damage', [b'{"index": 1, "param\n', b'\xff\xfe not UTF-8\n'])
def test_a_damaged_line_in_the_middle_loses_no_other_point(sweep, serial, tmp_path, damage):
    # One bad line in the middle deleted every finished point after it on resume (and a
    # byte that is not UTF-8 made the sweep impossible to resume).
    run_simsweep(sweep, tmp_path, workers=1)
    path = tmp_path / RESULTS_FILE
    lines = path.read_bytes().splitlines(keepends=True)
    lost = json.loads(lines[1])['index']
    path.write_bytes(lines[0] + damage + b''.join(lines[2:]))
    said = []
    assert run_simsweep(sweep, tmp_path, workers=1, notice=said.append) == (1, 4)
    assert read_results(tmp_path) == serial  # the three kept, the lost one computed again
    assert len(said) == 2 and f'{path}: line 2 skipped' in said[0], said
    assert lost in read_results(tmp_path)


def _resume(folder, capsys):
    code = main(['sweep', '--resume', str(folder)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and 'Traceback' not in err, err
    return err


def test_malformed_sweep_folders_are_refused_naming_the_file_and_line(sweep, tmp_path, capsys):
    # KeyError tracebacks on resume.
    folder = tmp_path / 'sweep'
    run_simsweep(sweep, folder, workers=1)
    definition = (folder / 'sweep.json').read_text()
    results = (folder / RESULTS_FILE).read_bytes()
    (folder / 'sweep.json').write_text('{}')
    assert "sweep.json: not a sweep definition: 'scenario' missing" in _resume(folder, capsys)
    (folder / 'sweep.json').write_bytes(b'\xff{')
    assert 'sweep.json: not UTF-8 text' in _resume(folder, capsys)
    (folder / 'sweep.json').write_text(definition.replace('"points": 4', '"points": "x"'))
    assert "sweep.json: points: 'x' is not a valid value" in _resume(folder, capsys)
    (folder / 'sweep.json').write_text(definition)
    for bad, needle in ((b'{"parameters": {}}\n', 'line 2: expected an integer index'),
                        (b'[1, 2]\n', 'line 2: expected a point record'),
                        (b'{"index": "3"}\n', 'line 2: expected an integer index'),
                        (b'{"index": 900}\n', 'line 2: index 900 is outside the grid of 4'),
                        (b'{"index": 0, "parameters": {"wall.stiffness": 1.0}}\n',
                         'line 2: the parameters of point 0')):
        lines = results.splitlines(keepends=True)
        (folder / RESULTS_FILE).write_bytes(lines[0] + bad + b''.join(lines[1:]))
        assert f'{RESULTS_FILE}: {needle}' in _resume(folder, capsys)
    assert (folder / 'sweep.json').read_text() == definition  # nothing rewritten


def test_an_output_folder_holding_something_else_is_refused(tmp_path, capsys):
    for output in (tmp_path / 'full', tmp_path / 'file'):
        if output.name == 'full':
            output.mkdir()
            (output / 'keep.txt').write_text('an earlier result')
        else:
            output.write_text('a file')
        code = main(['sweep', '--simulate', str(SCENARIO), '--axis', 'wall.stiffness=100:400',
                     '--points', '2', '--duration', '0.1', '--output', str(output)])
        err = capsys.readouterr().err
        assert code == 2 and 'Traceback' not in err and str(output) in err, err
    assert sorted(p.name for p in (tmp_path / 'full').iterdir()) == ['keep.txt']
    assert (tmp_path / 'file').read_text() == 'a file'


@pytest.mark.parametrize('arguments, needle', [
    (['--axis', 'plant.duration=1:2'], 'set by the run from the duration'),
    (['--axis', 'wall.stiffness=-5:10'], 'LOW -5.0 is outside wall.stiffness'),
    (['--axis', 'control.delay_steps=0:2'], 'HIGH 2.0 is outside control.delay_steps'),
    (['--axis', 'control.delay_steps=0:1', '--points', '4'], 'only 2 integers'),
    (['--axis', 'wall.stiffness=100:400', '--axis', 'impedance.stiffness=10:20', '--points',
      '3'], '--points 3 over 2 axes gives 1 value per axis'),
])
def test_axes_that_no_point_can_use_are_refused(tmp_path, capsys, arguments, needle):
    # Each ran and exited 0: every point refused, or repeated values, or one point for two axes.
    code = main(['sweep', '--simulate', str(SCENARIO), '--duration', '0.1', '--output',
                 str(tmp_path / 'out'), *arguments])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert not (tmp_path / 'out').exists()


def test_the_grid_is_said_exactly(scenario):
    sweep = SimSweep(scenario, [parse_axis('wall.stiffness=100:400'),
                                parse_axis('impedance.stiffness=10:20')], 5, 0.1)
    assert sweep.describe() == ('grid of 4 points (--points 5 rounded down to a whole grid): '
                                'wall.stiffness 2 values 100 to 400 x impedance.stiffness 2 '
                                'values 10 to 20')


def _server(reply):
    """A TCP service on 127.0.0.1 that is not a Dask scheduler; returns (address, stop)."""
    import socket
    import threading
    server = socket.create_server(('127.0.0.1', 0))
    connections = []

    def serve():
        while True:
            try:
                connection, _ = server.accept()
            except OSError:
                return
            connections.append(connection)
            if reply:
                connection.sendall(reply)
    threading.Thread(target=serve, daemon=True).start()

    def stop():
        server.close()
        for connection in connections:
            connection.close()
    return f'tcp://127.0.0.1:{server.getsockname()[1]}', stop


def test_a_scheduler_address_that_is_no_dask_scheduler_is_refused(tmp_path, capsys):
    # A traceback ("Unable to allocate 3.07 EiB") against garbage, a silent hang against an
    # HTTP server (which waits for a request).
    pytest.importorskip('distributed')
    from flexlink_impedance_controller.experiments.simulated_sweep import connect_scheduler
    from flexlink_msgs_py.errors import InputError
    address, stop = _server(b'\xff' * 8 + b'\x00\x10' * 64)
    try:
        code = main(['sweep', '--simulate', str(SCENARIO), '--axis', 'wall.stiffness=100:400',
                     '--points', '2', '--duration', '0.1', '--scheduler', address,
                     '--output', str(tmp_path / 'out')])
    finally:
        stop()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and f'--scheduler {address}: not a reachable Dask scheduler' in err[-1]
    assert 'Traceback' not in '\n'.join(err) and not (tmp_path / 'out').exists()
    address, stop = _server(b'')  # accepts and says nothing
    try:
        with pytest.raises(InputError, match='no Dask scheduler answered within 1 s'):
            connect_scheduler(address, timeout_s=1.0)
    finally:
        stop()


@settings(max_examples=6, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(wall=st.floats(30.0, 3000.0), stiffness=st.floats(10.0, 25.0),
       delay=st.sampled_from([0, 1]))
def test_property_a_drawn_point_is_its_batch_run(sweep, wall, stiffness, delay):
    """Each point's record (route resolved once, designs and plants built once per process)
    is ``flexlink batch SCENARIO --duration D --set ...`` of its values, bit for bit."""
    parameters = {'wall.stiffness': wall, 'impedance.stiffness': stiffness,
                  'control.delay_steps': delay}
    record = _evaluate_point(sweep.run_scenario, parameters)
    again = _evaluate_point(sweep.run_scenario, parameters)  # from the caches
    assert json.dumps(again, sort_keys=True) == json.dumps(record, sort_keys=True)
    sets = [f'{name}={value!r}' for name, value in parameters.items()]
    simulated_sweep_linear._RADII.clear()  # the expected radius computed afresh, not recalled
    expected = {'linear_spectral_radius': point_linear_radius(SCENARIO_OBJECT, sets)}
    try:
        result = run_batch(SCENARIO_OBJECT, sets, DURATION)
    except DesignError as error:
        assert record['status'] == 'refused' and record['reason'] == ' '.join(str(error).split())
    else:
        assert record['status'] == 'ok'
        expected.update(json_ready(summarize(result.run)), exit_code=result.exit_code,
                        reason=result.reason, peak_force_n=float(np.max(result.run.force)),
                        settling_time_s=_settling_time(result.run.t, result.run.force),
                        refused_commands=sum(result.faults.values()))
    for key, value in expected.items():
        assert record[key] == value, key


class _Scattered:
    def __init__(self, value, token):
        self.value, self.token = value, token


class _Task:
    def __init__(self, client, function, data, args):
        self.client, self.function, self.data, self.args = client, function, data, args

    def result(self):
        if self.data.token in self.client.lost:
            raise CancelledError(f'{self.function.__name__} cancelled for reason: lost '
                                 'dependencies.')
        records = self.function(self.data.value, *self.args)
        self.client.lost.add(1)  # the first scattered scenario goes with its worker
        return records

    def release(self):
        pass


class _LosingClient:
    """The part of a Dask client the sweep uses, run in this process, whose cluster loses
    the workers holding the first scattered scenario after its first task: every task on it
    is then cancelled (as the scheduler cancels tasks with lost dependencies)."""

    def __init__(self):
        self.scatters, self.lost = 0, set()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def scatter(self, value, broadcast=False):
        self.scatters += 1
        return _Scattered(value, self.scatters)

    def submit(self, function, data, *args, pure=True):
        return _Task(self, function, data, args)


def test_tasks_cancelled_for_a_lost_scattered_scenario_run_on_it_scattered_again(sweep, serial):
    missing = list(enumerate(grid_points(sweep.axes, sweep.points)))
    client = _LosingClient()
    chunks = [[point] for point in missing]
    records = [record for chunk in _dask_results(sweep, chunks, client, window=4)
               for record in chunk]
    # scattered once more for the loss (not once per cancelled task), every point once
    assert client.scatters == 2
    assert [record['index'] for record in records] == sorted(serial)
    assert {record.pop('index'): record for record in records} == {
        index: {key: value for key, value in record.items() if key != 'index'}
        for index, record in serial.items()}
