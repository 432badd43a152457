"""The ``realtime`` clock at 1 kHz over a 10 s run (issues 5 and 11).

Runs case (a) through ``flexlink run`` (one process, then four) with
``plant.clock = realtime`` (the plant steps on a 1 ms wall-clock timer with the latest command
held), and reads from the bag the plant's own report (``plant_faults``, status
``realtime_stats``): the wall-clock period between timer callbacks (p50, p99, max) and the
number of steps whose command came late (the ``realtime.fallback`` was applied). Also reports
the jitter of ``/clock`` as received by the recorder. Targets (issue 11): four processes
stable over the 10 s of case (a) (the run completes) with late commands < 5 % of the steps,
one process < 1 %; the timer period p99 is reported. A command computed from the state of
tick k that arrives before tick k + 1 is applied at k + 1; a later one counts as late. Figures
are printed last; exits 1 when a target is missed.
"""

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def measure(duration, single_process, delay_steps=0):
    """One realtime run; return a dict of figures (``failed`` says why the run ended early)."""
    from flexlink_msgs_py import bag, contract
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / 'realtime'
        command = [str(Path(sys.executable).parent / 'flexlink'), 'run',
                   str(REPO / 'scenarios' / 'case_a.yaml'), '--duration', str(duration),
                   '--set', 'plant.clock=realtime', '--set', f'control.delay_steps={delay_steps}',
                   '--output', str(folder), '--no-analyze',
                   '--single-process' if single_process else '--processes']
        result = subprocess.run(command, capture_output=True, text=True)
        if not (folder / 'bag' / 'metadata.yaml').is_file():
            raise RuntimeError(f'no bag: {result.stdout}{result.stderr}')
        topics = bag.read_bag(folder / 'bag')
    stats = None
    for _, msg in topics.get(contract.PLANT_FAULTS.name, []):
        for event in contract.read_events(msg)[1]:
            if event['name'] == 'realtime_stats':
                stats = event
    if stats is None:
        raise RuntimeError('the plant published no realtime_stats')
    clock_log = np.array(sorted(t for t, _ in topics[contract.CLOCK.name]), dtype=float)
    received = np.diff(clock_log) * 1e-9
    failed = None
    if result.returncode != 0:
        lines = [line for line in result.stdout.splitlines() if line.startswith('case_a: ')]
        failed = lines[-1] if lines else f'exit {result.returncode}'
    return {'steps': int(stats['steps']), 'late': int(stats['late_steps']),
            'p50': float(stats['period_p50_s']), 'p99': float(stats['period_p99_s']),
            'max': float(stats['period_max_s']), 'clock_p50': np.percentile(received, 50),
            'clock_p99': np.percentile(received, 99), 'clock_max': received.max(),
            'failed': failed}


#: Largest share of late commands [%] per mode (issue 11).
LATE_LIMITS = {'one process': 1.0, 'four processes': 5.0}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=10.0, help='simulated seconds')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + (os.getpid() + 37) % 100))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    results = {'one process': measure(args.duration, True),
               'four processes': measure(args.duration, False)}
    print(f'realtime clock, {args.duration:g} s at 1 kHz, case (a)')
    missed = []
    for mode, r in results.items():
        late = 100.0 * r['late'] / max(r['steps'], 1)
        print(f'{mode}:')
        print(f'  timer period: p50 {r["p50"] * 1e3:.3f} ms, p99 {r["p99"] * 1e3:.3f} ms, '
              f'max {r["max"] * 1e3:.3f} ms over {r["steps"]} steps')
        print(f'  /clock at the recorder: p50 {r["clock_p50"] * 1e3:.3f} ms, p99 '
              f'{r["clock_p99"] * 1e3:.3f} ms, max {r["clock_max"] * 1e3:.3f} ms')
        limit = LATE_LIMITS[mode]
        print(f'  late commands: {r["late"]} of {r["steps"]} steps ({late:.1f} %, target '
              f'< {limit:g} %): {"met" if late < limit else "MISSED"}')
        if late >= limit:
            missed.append(f'{mode} late commands')
        if r['failed']:
            print(f'  run ended early (not stable over {args.duration:g} s): {r["failed"]}')
            missed.append(f'{mode} stable run')
    if missed:
        print('TARGET MISSED: ' + ', '.join(missed))
        return 1
    print('targets met')
    return 0


if __name__ == '__main__':
    sys.exit(main())
