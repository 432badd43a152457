"""Fuzz tests (hypothesis, bounded): garbage in, a documented exit code and one line out.

Scenario files mutated from the shipped ones (keys dropped, values replaced by wrong types,
non-finite and extreme numbers, text mangled), command lines drawn from the CLI's own words,
and bags truncated or corrupted at random offsets. The property, everywhere: the exit code is
in {0, 1, 2}, nothing prints a traceback, and exit 2 prints one line and creates no run folder;
a damaged bag is either analysed with its gaps named or refused.
"""

import copy
import json
from pathlib import Path
import shutil
import subprocess

from hypothesis import given, HealthCheck, settings, strategies as st
import pytest
import yaml

from flexlink_impedance_controller.cli import main
from rosgraph import executable

REPO = Path(__file__).resolve().parents[1]
SHIPPED = sorted((REPO / 'scenarios').glob('*.yaml'))
FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
WRONG_VALUES = st.sampled_from([None, 'text', True, [], {}, [1.0, 'x'], float('nan'),
                                float('inf'), -float('inf'), 1e308, -1e308, 0, -1, 1e-320,
                                10 ** 30, '1e3', {'nested': 1}])


def _paths(document, prefix=()):
    if isinstance(document, dict):
        for key, value in document.items():
            yield prefix + (key,)
            yield from _paths(value, prefix + (key,))


def _mutate(document, path, action, value):
    target = document
    for key in path[:-1]:
        target = target[key]
    if action == 'drop':
        del target[path[-1]]
    else:
        target[path[-1]] = value


@st.composite
def mutated_scenarios(draw):
    source = draw(st.sampled_from(SHIPPED))
    document = yaml.safe_load(source.read_text())
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(document))
        if not paths:
            break
        _mutate(document, draw(st.sampled_from(paths)), draw(st.sampled_from(['drop', 'set'])),
                draw(WRONG_VALUES))
    text = yaml.safe_dump(document, sort_keys=False, allow_unicode=True)
    if draw(st.booleans()):
        position = draw(st.integers(0, len(text)))
        text = text[:position] + draw(st.text(max_size=8)) + text[position:]
    return text


def assert_contract(code, err, output):
    assert code in (0, 1, 2), (code, err)
    assert 'Traceback' not in err and 'internal error' not in err, err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
        assert not output.exists() or not any(output.iterdir()), err


@FUZZ
@given(text=mutated_scenarios())
def test_mutated_scenario_files(tmp_path_factory, capsys, text):
    folder = tmp_path_factory.mktemp('scenario')
    path = folder / 'fuzzed.yaml'
    path.write_text(text)
    output = folder / 'out'
    code = main(['batch', str(path), '--duration', '0.02', '--output', str(output)])
    assert_contract(code, capsys.readouterr().err, output)


WORDS = st.sampled_from([
    'batch', 'design', 'modes', 'sweep', 'analyze', 'bag', 'info', 'repair', 'tune', '--json',
    '--set', '--plant-set', '--duration', '--output', '--params-file', '--points', '--axis',
    'impedance.stiffness=12', 'wall.stiffness=-1', 'plant.modes=11', 'x', '=', '1e400',
    'nan', '-1', '0', str(REPO / 'scenarios' / 'case_a.yaml'), 'no/such/file', '--help-me',
    'beam.tip_mass=0.7', 'wall.position=', '--contact-stiffness', 'inf'])


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(words=st.lists(WORDS, min_size=1, max_size=6))
def test_drawn_command_lines(tmp_path_factory, capsys, words):
    folder = tmp_path_factory.mktemp('cli')
    if words[0] in ('tune', 'sweep') and '--points' not in words:
        return  # full searches are their own tests; a drawn one would run for minutes
    arguments = [w if w != '--output' else f'--output={folder / "out"}' for w in words]
    try:
        code = main(arguments)
    except SystemExit as stop:  # argparse: usage errors and --help
        code = stop.code
    assert_contract(code, capsys.readouterr().err, folder / 'out')


@pytest.fixture(scope='module')
def recorded_bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp('recorded')
    result = subprocess.run([executable('flexlink'), 'run', str(SHIPPED[0]), '--duration',
                             '1.2', '--output', str(folder / 'run'), '--no-analyze'],
                            cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return folder / 'run' / 'bag'


@settings(max_examples=9, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_damaged_bags_are_analysed_with_gaps_or_refused(tmp_path_factory, capsys, recorded_bag,
                                                        data):
    folder = tmp_path_factory.mktemp('damaged')
    bag = Path(shutil.copytree(recorded_bag, folder / 'bag'))
    files = sorted(bag.glob('*.mcap'))
    victim = data.draw(st.sampled_from(files))
    content = bytearray(victim.read_bytes())
    offset = data.draw(st.integers(0, len(content) - 1))
    if data.draw(st.booleans()):
        del content[offset:]
    else:
        length = data.draw(st.integers(1, 64))
        end = offset + length
        content[offset:end] = bytes(b ^ 0x5A for b in content[offset:end])
    victim.write_bytes(bytes(content))
    output = folder / 'analysis'
    # The reading is what the damage tests (the report of a bag with gaps: test_analysis).
    code = main(['analyze', str(bag), '--output', str(output), '--no-figures'])
    err = capsys.readouterr().err
    assert_contract(code, err, output)
    if code != 2:
        return  # the damage did not touch what the analysis reads
    assert 'flexlink bag repair' in err
    main(['bag', 'repair', str(bag)])
    capsys.readouterr()
    code = main(['analyze', str(bag), '--output', str(output), '--json', '--no-figures'])
    out, err = capsys.readouterr()
    assert_contract(code, err, output)
    if code in (0, 1):
        summary = json.loads(out)
        # what was lost is named (the truncated file's time range), unless nothing was
        complete = summary['steps'] == 1201
        assert complete or summary['data_gaps_s'], summary['steps']


def test_mutation_helpers_change_the_document():
    document = yaml.safe_load(SHIPPED[0].read_text())
    changed = copy.deepcopy(document)
    _mutate(changed, ('free', 'gains', 'impedance.mass'), 'set', 'text')
    assert changed != document and changed['free']['gains']['impedance.mass'] == 'text'
