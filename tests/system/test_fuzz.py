"""Fuzz tests (hypothesis, bounded): garbage in, a documented exit code and one line out.

Scenario files mutated from the shipped ones (keys dropped, values replaced by wrong types,
non-finite and extreme numbers, text mangled), command lines drawn from the CLI's own words,
and bags truncated or corrupted at random offsets. The property, everywhere: the exit code is
in {0, 1, 2}, nothing prints a traceback, and exit 2 prints one line and creates no run folder;
a damaged bag is either analysed with its gaps named or refused.

Then one strategy per file format the project reads (scenario, parameter file, sweep.json,
points.jsonl, bag metadata) that draws documents breaking a rule for sure: each is refused
with exit 2 and one line naming the file, no traceback, nothing written.
"""

import copy
import json
from pathlib import Path
import shutil
import subprocess

from hypothesis import given, HealthCheck, settings, strategies as st
import pytest
import yaml

from flexlink_impedance_controller.cli.main import main
from support.rosgraph import executable

REPO = Path(__file__).resolve().parents[2]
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


# --- hostile documents, one strategy per file format the project reads ---------------------
#
# Each draws documents that break a rule for sure (not merely ones that might), and asserts
# the refusal: exit 2, one line that names the file, no traceback, nothing written.

HOSTILE = settings(max_examples=25, deadline=None, derandomize=True,
                   suppress_health_check=[HealthCheck.function_scoped_fixture,
                                          HealthCheck.too_slow])
#: Values no key of any format accepts where a value is expected.
ALWAYS_WRONG = st.sampled_from([None, float('nan'), float('inf'), -float('inf'), 10 ** 400,
                                [1.0, 'x'], {'bogus_key': 1}])
IDENTIFIERS = st.from_regex(r'x_[a-z][a-z0-9_]{0,10}', fullmatch=True)


def assert_refused(code, err, path, untouched):
    """Exit 2, one line naming ``path``, no traceback, and ``untouched()`` still true."""
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and 'Traceback' not in err and 'internal error' not in err, err
    assert str(path) in lines[0], (str(path), lines[0])
    assert untouched(), 'something was written'


@st.composite
def text_damage(draw, text):
    """``text`` broken below the document's structure: not UTF-8, a key given twice, bad YAML."""
    data = text.encode()
    how = draw(st.sampled_from(['not_utf8', 'twice', 'unclosed']))
    if how == 'not_utf8':
        position = draw(st.integers(0, len(data)))
        return data[:position] + draw(st.sampled_from([b'\xff', b'\xc3\x28', b'\xed\xa0\x80'])) \
            + data[position:]
    if how == 'twice':  # the first top-level key once more, before the document
        first = next(line for line in text.splitlines()
                     if line[:1] not in ('', '#', ' ', '-') and ':' in line)
        return (first + '\n' + text).encode()
    return (text + '\n' + draw(st.sampled_from(['[', '{a: 1', '"open', '- [x']))).encode()


def _leaves(document, prefix=()):
    if isinstance(document, dict):
        for key, value in document.items():
            if isinstance(value, dict) and value:
                yield from _leaves(value, prefix + (key,))
            else:
                yield prefix + (key,)


@st.composite
def hostile_scenarios(draw):
    source = draw(st.sampled_from(SHIPPED))
    text = source.read_text()
    if draw(st.booleans()):
        return draw(text_damage(text))
    document = yaml.safe_load(text)
    if draw(st.booleans()):
        _mutate(document, draw(st.sampled_from(list(_leaves(document)))), 'set',
                draw(ALWAYS_WRONG))
    else:
        mappings = [()] + [p for p in _paths(document) if isinstance(
            _get(document, p), dict) and p[0] not in ('plant', 'pinned', 'simulated_plant')
            and p[-1] != 'gains']
        target = _get(document, draw(st.sampled_from(mappings)))
        target[draw(IDENTIFIERS)] = 1.0  # a key no mapping of the schema has
    return yaml.safe_dump(document, sort_keys=False, allow_unicode=True).encode()


def _get(document, path):
    for key in path:
        document = document[key]
    return document


@HOSTILE
@given(data=hostile_scenarios())
def test_hostile_scenario_files_are_refused_naming_the_file(tmp_path_factory, capsys, data):
    folder = tmp_path_factory.mktemp('scenario')
    path = folder / 'hostile.yaml'
    path.write_bytes(data)
    output = folder / 'out'
    code = main(['batch', str(path), '--duration', '0.02', '--output', str(output)])
    assert_refused(code, capsys.readouterr().err, path, lambda: not output.exists())


CONFIG = REPO / 'ros_ws' / 'src' / 'flexlink_plant' / 'config' / 'flexlink.yaml'


@st.composite
def hostile_parameter_files(draw):
    text = CONFIG.read_text()
    if draw(st.booleans()):
        return draw(text_damage(text))
    document = yaml.safe_load(text)
    section = draw(st.sampled_from(sorted(document)))
    how = draw(st.sampled_from(['node', 'name', 'value', 'body', 'parameters']))
    if how == 'node':  # a section for a node the graph does not have
        document[draw(st.sampled_from(['', '/', '/**/', '/arm1/'])) + draw(IDENTIFIERS)] = \
            {'ros__parameters': {'wall.stiffness': 1.0}}
    elif how == 'name':  # a parameter no node declares
        document[section]['ros__parameters'][draw(IDENTIFIERS)] = 1.0
    elif how == 'value':
        leaves = list(_leaves(document[section]['ros__parameters']))
        _mutate(document[section]['ros__parameters'], draw(st.sampled_from(leaves)), 'set',
                draw(ALWAYS_WRONG))
    elif how == 'body':
        document[section] = draw(st.sampled_from([[1], 3, 'text', None]))
    else:
        document[section]['ros__parameters'] = draw(st.sampled_from([[1], 3, 'text']))
    return yaml.safe_dump(document, sort_keys=False).encode()


@HOSTILE
@given(data=hostile_parameter_files(), command=st.sampled_from(['batch', 'design']))
def test_hostile_parameter_files_are_refused_naming_the_file(tmp_path_factory, capsys, data,
                                                             command):
    folder = tmp_path_factory.mktemp('params')
    path = folder / 'hostile_params.yaml'
    path.write_bytes(data)
    output = folder / 'out'
    arguments = [command, '--params-file', str(path)]
    if command == 'batch':
        arguments += [str(SHIPPED[0]), '--duration', '0.02', '--output', str(output)]
    code = main(arguments)
    assert_refused(code, capsys.readouterr().err, path, lambda: not output.exists())


@pytest.fixture(scope='module')
def sweep_folder(tmp_path_factory):
    """A finished sweep of two points (sweep.json, points.jsonl)."""
    folder = tmp_path_factory.mktemp('sweep') / 'done'
    assert main(['sweep', '--simulate', str(SHIPPED[0]), '--axis', 'wall.stiffness=100:400',
                 '--points', '2', '--duration', '0.05', '--workers', '1', '--output',
                 str(folder)]) == 0
    return folder


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@st.composite
def hostile_sweep_definitions(draw, text):
    if draw(st.booleans()):
        return draw(st.sampled_from([b'\xff{}', b'{"scenario": ', b'[]', b'3', b'"x"',
                                     b'null', b'{}']))
    document = json.loads(text)
    key = draw(st.sampled_from(['scenario', 'axes', 'points', 'duration_s', 'params_file']))
    if draw(st.booleans()):
        del document[key]
    else:
        wrong = {'scenario': [3, None, [], True], 'axes': ['x', [], [3], None],
                 'points': ['4', 0, -1, 1.5, True, None], 'duration_s': ['1', [], True],
                 'params_file': [3, [], True]}[key]
        document[key] = draw(st.sampled_from(wrong))
    return json.dumps(document).encode()


@HOSTILE
@given(data=st.data())
def test_hostile_sweep_definitions_are_refused_naming_the_file(tmp_path_factory, capsys,
                                                               sweep_folder, data):
    folder = Path(shutil.copytree(sweep_folder, tmp_path_factory.mktemp('resume') / 's'))
    path = folder / 'sweep.json'
    path.write_bytes(data.draw(hostile_sweep_definitions(path.read_text())))
    before = _snapshot(folder)
    code = main(['sweep', '--resume', str(folder)])
    assert_refused(code, capsys.readouterr().err, path, lambda: _snapshot(folder) == before)


@st.composite
def foreign_records(draw, lines):
    """A readable line that is no record of this sweep, put among the real ones."""
    record = json.loads(draw(st.sampled_from(lines)))
    how = draw(st.sampled_from(['type', 'no_index', 'index', 'range', 'parameters']))
    if how == 'type':
        bad = draw(st.sampled_from([[], [1, 2], 3, 'text', None, True]))
    elif how == 'no_index':
        del record['index']
        bad = record
    elif how == 'index':
        record['index'] = draw(st.sampled_from(['0', 1.0, True, None, [0]]))
        bad = record
    elif how == 'range':
        record['index'] = draw(st.sampled_from([-1, 2, 10 ** 6, -10 ** 30]))
        bad = record
    else:
        record['parameters'] = draw(st.sampled_from([{}, {'wall.stiffness': 1.0}, None, 3]))
        bad = record
    position = draw(st.integers(0, len(lines)))
    return lines[:position] + [json.dumps(bad)] + lines[position:], position + 1


@HOSTILE
@given(data=st.data())
def test_foreign_point_records_are_refused_naming_the_file_and_line(tmp_path_factory, capsys,
                                                                    sweep_folder, data):
    folder = Path(shutil.copytree(sweep_folder, tmp_path_factory.mktemp('resume') / 's'))
    path = folder / 'points.jsonl'
    lines, number = data.draw(foreign_records(path.read_text().splitlines()))
    path.write_text('\n'.join(lines) + '\n')
    before = _snapshot(folder)
    code = main(['sweep', '--resume', str(folder)])
    err = capsys.readouterr().err
    assert_refused(code, err, path, lambda: _snapshot(folder) == before)
    assert f'line {number}:' in err


@st.composite
def hostile_bag_metadata(draw, text):
    if draw(st.booleans()):
        return draw(text_damage(text))
    document = yaml.safe_load(text)
    info = document['rosbag2_bagfile_information']
    how = draw(st.sampled_from(['top', 'info', 'custom', 'custom_value', 'scenario_yaml',
                                'scenario']))
    if how == 'top':
        document = draw(st.sampled_from([[1], 'text', 3, {'other': 1}]))
    elif how == 'info':
        document['rosbag2_bagfile_information'] = draw(st.sampled_from([[1], 'text', 3]))
    elif how == 'custom':
        info['custom_data'] = draw(st.sampled_from([[1], 'text', 3]))
    elif how == 'custom_value':
        info['custom_data']['scenario_yaml'] = draw(st.sampled_from([3, [1], {'a': 1}]))
    elif how == 'scenario_yaml':
        info['custom_data']['scenario_yaml'] = draw(st.sampled_from(
            ['name: [x', 'a: 1\na: 2\n', '{unclosed', 'name: "x\n']))
    else:
        scenario = yaml.safe_load(info['custom_data']['scenario_yaml'])
        _mutate(scenario, draw(st.sampled_from(list(_leaves(scenario)))), 'set',
                draw(ALWAYS_WRONG))
        info['custom_data']['scenario_yaml'] = yaml.safe_dump(scenario)
    return yaml.safe_dump(document, sort_keys=False).encode()


@HOSTILE
@given(data=st.data())
def test_hostile_bag_metadata_is_refused_naming_the_file(tmp_path_factory, capsys,
                                                         recorded_bag, data):
    folder = tmp_path_factory.mktemp('metadata')
    bag = Path(shutil.copytree(recorded_bag, folder / 'bag'))
    path = bag / 'metadata.yaml'
    path.write_bytes(data.draw(hostile_bag_metadata(path.read_text())))
    output = folder / 'analysis'
    code = main(['analyze', str(bag), '--output', str(output), '--no-figures'])
    assert_refused(code, capsys.readouterr().err, bag,
                   lambda: not output.exists() or not any(output.iterdir()))
