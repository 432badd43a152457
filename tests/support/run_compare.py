"""``flexlink run`` against ``flexlink batch`` on one command line (the test helpers).

:func:`compare` runs the node graph as a user does (``flexlink run``, its own process) and the
ROS-free engine (``flexlink batch``) on the same arguments, and checks the same exit code and,
when both run, bit-identical trajectories, events and summaries.
"""

import json
from pathlib import Path
import subprocess

import numpy as np

from flexlink_impedance_controller.runs.bag_data import run_from_bag
from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.scenario.schema import load_scenario
from support.rosgraph import executable

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / 'scenarios'
SERIES = ('t', 'theta', 'theta_dot', 'q', 'q_dot', 'x', 'x_dot', 'force', 'tau', 'u', 'x_d',
          's', 'eta', 'impedance_error')
#: Summary keys that are about the wall clock or the engine, not the simulation.
NOT_COMPARED = {'wall_time_s', 'engine', 'batch_engine', 'batch_engine_fallback', 'claims',
                'bag', 'counts', 'realtime'}


def start_run(folder, scenario, arguments):
    # summary.json as batch writes it without --figures: the figures are not compared.
    return subprocess.Popen(
        [executable('flexlink'), 'run', str(SCENARIOS / scenario), '--output', str(folder),
         '--no-figures', *arguments], cwd=REPO, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)


def finish(process, timeout=300):
    try:
        out, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
    return process.returncode, out


def batch(tmp_path, scenario, arguments):
    result = subprocess.run(
        [executable('flexlink'), 'batch', str(SCENARIOS / scenario), '--json', '--output',
         str(tmp_path / 'batch'), *arguments], cwd=REPO, capture_output=True, text=True,
        timeout=300)
    summary = json.loads(result.stdout) if result.returncode in (0, 1) and result.stdout \
        else None
    return result.returncode, summary, result.stderr


def assert_same_run(folder, scenario, arguments, batch_summary):
    """The bag of ``flexlink run`` equals the batch engine, series and summary."""
    sets = [arguments[i + 1] for i, a in enumerate(arguments) if a == '--set']
    plant_sets = [arguments[i + 1] for i, a in enumerate(arguments) if a == '--plant-set']
    duration = (float(arguments[arguments.index('--duration') + 1])
                if '--duration' in arguments else None)
    reference = run_batch(load_scenario(SCENARIOS / scenario), sets, duration,
                          plant_sets=plant_sets).run
    run = run_from_bag(folder / 'bag')
    for name in SERIES:
        np.testing.assert_array_equal(getattr(run, name), getattr(reference, name),
                                      err_msg=name)
    switches = ('contact_gains', 'contact_desired')  # the graph also reports start and end
    assert [(e['what'], e['time_s'], e['accepted'], e['reason']) for e in run.events
            if e['what'] in switches] == \
        [(e['what'], e['time_s'], e['accepted'], e['reason']) for e in reference.events]
    summary = json.loads((folder / 'summary.json').read_text())
    for key in sorted(set(summary) | set(batch_summary)):
        if key not in NOT_COMPARED:
            assert summary.get(key) == batch_summary.get(key), key
    return run, summary


def compare(tmp_path, scenario, arguments):
    """Run both engines; return (exit code, run data or None, summary or None).

    ``--processes`` (the graph as four processes) is an option of ``flexlink run`` only.
    """
    code, out = finish(start_run(tmp_path / 'run', scenario, arguments))
    arguments = [a for a in arguments if a != '--processes']
    batch_code, batch_summary, batch_err = batch(tmp_path, scenario, arguments)
    assert code == batch_code, (out[-3000:], batch_err)
    if code == 2:
        assert not (tmp_path / 'run').exists() and not (tmp_path / 'batch').exists()
        assert out.strip().splitlines()[-1] == batch_err.strip().splitlines()[-1]
        return code, None, None
    run, summary = assert_same_run(tmp_path / 'run', scenario, arguments, batch_summary)
    return code, run, summary
