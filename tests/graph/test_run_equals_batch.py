"""``flexlink run`` equals ``flexlink batch`` for any input, and concurrent runs never mix.

Each run starts the node graph as a user does (``flexlink run``, its own process); its bag is
read back and compared with the ROS-free engine run on the same command line: the same exit
code and, when both run, bit-identical trajectories and summaries. The cases are those of the
parameter-route issue (each once broken), a property test over drawn overrides, the command
delay (one and four processes), and four runs started at once in one ROS domain.
"""

import os

from hypothesis import example, given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
import yaml

from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.runs.parameters import resolve_run
from flexlink_impedance_controller.scenario.schema import load_scenario

from support.run_compare import assert_same_run, batch, compare, finish, SCENARIOS, start_run


def test_set_pins_a_gain_that_the_scenario_switches(tmp_path):
    # The README's line: the scenario used to re-apply its own free-phase gains at t = 0,
    # so the run ignored --set while batch honoured it.
    code, run, summary = compare(tmp_path, 'case_a.yaml',
                                 ['--duration', '2', '--set', 'impedance.stiffness=20.0'])
    assert code == 0
    plain = run_batch(load_scenario(SCENARIOS / 'case_a.yaml'), duration=2).run
    assert not np.array_equal(run.x, plain.x)
    switch = next(e for e in run.events if e['what'] == 'contact_gains')
    assert 'pinned by --set' in switch['reason'] and 'impedance.stiffness = 20.0' in \
        switch['reason']
    assert summary['contact_time_s'] == pytest.approx(1.700, abs=1e-9)
    # params.yaml records what the nodes started with, the effective scenario the pin.
    params = (tmp_path / 'run' / 'params.yaml').read_text()
    assert 'impedance.stiffness: 20.0' in params
    assert 'pinned:' in (tmp_path / 'run' / 'scenario.yaml').read_text()


def test_strict_validation_set_on_the_command_line_refuses_the_switch(tmp_path):
    # The wall nearer the start point: contact, and the refused switch, at 0.44 s.
    code, run, _ = compare(tmp_path, 'case_c_k8.yaml',
                           ['--duration', '1', '--set', 'validation.strict=true',
                            '--set', 'wall.position=0.1'])
    assert code == 1
    switch = next(e for e in run.events if e['what'] == 'contact_gains')
    assert not switch['accepted']


def test_command_limit_is_the_same_rule_in_both_engines(tmp_path):
    code, run, _ = compare(tmp_path, 'case_a.yaml',
                           ['--duration', '0.2', '--set', 'command.max_abs=5'])
    assert code == 0
    assert np.all(run.q == 0.0)  # every command refused: u = 0 held, the link at rest


@pytest.mark.parametrize('arguments, text', [
    (['--set', 'plant.step=0.002'], 'whole multiple of plant.step = 0.002 s'),
    (['--set', 'plant.duration=1.0'], 'plant.duration'),
    (['--set', 'control.period=0.002'], 'spectral radius'),
])
def test_refused_before_anything_starts_in_both_engines(tmp_path, arguments, text):
    code, _, _ = compare(tmp_path, 'case_a.yaml', ['--duration', '0.2', *arguments])
    assert code == 2


def test_finer_plant_step_gives_the_same_run_in_both_engines(tmp_path):
    code, run, _ = compare(tmp_path, 'case_a.yaml',
                           ['--duration', '0.1', '--set', 'plant.step=0.0002'])
    assert code == 0
    assert run.t.size == 501 and np.isfinite(run.u[:-1]).sum() == 100


def test_recorder_window_from_the_command_line_is_honoured(tmp_path):
    code, _, _ = compare(tmp_path, 'case_a.yaml',
                         ['--duration', '0.2', '--set', 'sync.recorder_window=20'])
    assert code == 0
    assert 'sync.recorder_window: 20' in (tmp_path / 'run' / 'params.yaml').read_text()


@pytest.mark.parametrize('count', [4])  # four at once: every pair of them meets too
def test_concurrent_runs_in_one_domain_each_equal_their_batch(tmp_path, count):
    # Different walls, so that a mixed-up message would show in the trajectories.
    jobs = [(f'job{i}', ['--duration', '0.3', '--set', 'wall.position=0.09',
                         '--set', f'wall.stiffness={1000.0 * (i + 1)}'])
            for i in range(count)]
    environment = dict(os.environ)  # one domain for all: the runs must keep apart
    processes = {name: start_run(tmp_path / name, 'case_a.yaml', arguments)
                 for name, arguments in jobs}
    try:
        results = {name: finish(process) for name, process in processes.items()}
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.kill()
    assert environment == dict(os.environ)
    domains = set()
    for name, arguments in jobs:
        code, out = results[name]
        assert code == 0, out[-3000:]
        domains.add(next(line for line in out.splitlines() if 'ROS domain' in line))
        batch_code, summary, err = batch(tmp_path / name, 'case_a.yaml', arguments)
        assert batch_code == 0, err
        run, _ = assert_same_run(tmp_path / name, 'case_a.yaml', arguments, summary)
        assert np.max(run.force) > 0.0
        clock = run.metadata['counts']
        assert clock.get('clock', clock.get('/clock')) == run.t.size
    assert len(domains) == count


#: The example law of examples/ (docs/writing-a-controller.md), with its own parameter.
EXAMPLE_LAW = 'flexlink_examples.hub_impedance:HubImpedanceLaw'
# Overrides drawn for the property test: valid and invalid values of plant, wall,
# controller and scenario parameters (each example is a full graph run, so few of them).
OVERRIDES = st.lists(st.sampled_from([
    'impedance.stiffness=12.0', 'impedance.damping=2.4', 'impedance.mass=0.05',
    'reaching.alpha=800.0', 'reaching.k=0.0', 'vibration.alpha=80.0', 'design.modes=1',
    'wall.position=0.085', 'wall.stiffness=2000.0', 'wall.damping=0.5',
    'initial.tip_position=0.079', 'command.max_abs=200.0', 'plant.modes=3',
    'beam.tip_mass=0.7', 'plant.step=0.0005', 'validation.strict=false',
    'impedance.mass=-1.0', 'wall.stiffness=abc', 'no.such=1', 'design.modes=7',
    'plant.step=0.0015', 'reaching.alpha=3000.0', 'vibration.poles=[-1.0]',
    'plant-set beam.tip_mass=0.7', 'plant-set plant.modes=3', 'plant-set wall.stiffness=5',
    'control.delay_steps=1', 'control.delay_steps=2',
    # controller.law (a law that fails the strict check refuses the run in both engines; with
    # 'law ' the law runs: validation.strict=false, the example law with its own parameter)
    'controller.law=collocated_pd', 'law collocated_pd', f'law {EXAMPLE_LAW}',
    'hub_impedance.force_feedback=0.25',
]), min_size=1, max_size=3, unique=True)
#: What a drawn 'law NAME' sets.
LAW_SETS = {'collocated_pd': ['controller.law=collocated_pd', 'validation.strict=false'],
            EXAMPLE_LAW: [f'controller.law={EXAMPLE_LAW}', 'validation.strict=false',
                          'hub_impedance.force_feedback=0.5']}


# Six draws and two examples: the eight graph runs (two of them refused) of before the law
# was drawn, so the test takes about as long.
@settings(max_examples=6, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sets=OVERRIDES)
# The derandomized draws do not pick the delay: it is drawn here, with a contact switch in
# the 0.25 s (at 0.217 s).
@example(sets=['control.delay_steps=1', 'wall.position=0.085'])
# Nor the example law run (the draws refuse collocated_pd by its strict check): here with its
# own parameter and the scenario's switch at contact.
@example(sets=[f'law {EXAMPLE_LAW}', 'wall.position=0.085'])
def test_property_run_equals_batch_for_drawn_overrides(tmp_path_factory, sets):
    tmp_path = tmp_path_factory.mktemp('drawn')
    arguments = ['--duration', '0.25']
    plant_sets = [text.split(' ', 1)[1] for text in sets if text.startswith('plant-set ')]
    sets = [law_set for text in sets if not text.startswith('plant-set ')
            for law_set in (LAW_SETS[text[4:]] if text.startswith('law ') else [text])]
    for text in sets:
        arguments += ['--set', text]
    for text in plant_sets:
        arguments += ['--plant-set', text]
    code, _, _ = compare(tmp_path, 'case_a.yaml', arguments)
    try:
        resolve_run(load_scenario(SCENARIOS / 'case_a.yaml'), sets, duration=0.25,
                    plant_sets=plant_sets)
        expected = {0, 1}
    except ValueError:
        expected = {2}
    assert code in expected


def test_plant_set_changes_the_simulated_plant_only(tmp_path):
    code, run, _ = compare(tmp_path, 'case_a.yaml',
                           ['--duration', '0.3', '--plant-set', 'beam.tip_mass=0.726'])
    assert code == 0
    params = yaml.safe_load((tmp_path / 'run' / 'params.yaml').read_text())
    plant = params['/**/flexlink_plant']['ros__parameters']
    controller = params['/**/impedance_controller']['ros__parameters']
    assert plant['beam.tip_mass'] == 0.726 and controller['beam.tip_mass'] == 0.66
    nominal = run_batch(load_scenario(SCENARIOS / 'case_a.yaml'), duration=0.3).run
    assert not np.array_equal(run.x, nominal.x)


def test_delayed_command_gives_the_same_run_in_both_engines(tmp_path):
    # control.delay_steps = 1: the command of instant k applies at k + 1, the graph pipelines
    # plant and controller, and the gain switch at contact still lands on the same step.
    # The wall nearer the start point: contact at 0.428 s, the switch at 0.437 s.
    code, run, summary = compare(tmp_path, 'case_a.yaml',
                                 ['--duration', '0.8', '--set', 'control.delay_steps=1',
                                  '--set', 'wall.position=0.1'])
    assert code == 0
    assert np.isnan(run.u[0]) and np.all(np.isfinite(run.u[1:-1]))  # the first: held 0
    assert summary['contact_time_s'] == pytest.approx(0.428)
    switch = next(e for e in run.events if e['what'] == 'contact_gains')
    assert switch['accepted'] and switch['time_s'] == pytest.approx(0.437)


def test_delayed_command_with_a_finer_plant_step_and_a_refused_switch_in_four_processes(
        tmp_path):
    # The plant steps twice per control period, commands arrive a period ahead of their
    # state and the refused switch lets the last computed command still apply: the four
    # processes end on the same state as the batch engine.
    code, run, _ = compare(tmp_path, 'case_c_k8.yaml',
                           ['--duration', '1', '--processes', '--set', 'validation.strict=true',
                            '--set', 'wall.position=0.1',
                            '--set', 'plant.step=0.0005', '--set', 'control.delay_steps=1'])
    assert code == 1
    switch = next(e for e in run.events if e['what'] == 'contact_gains')
    assert not switch['accepted']
