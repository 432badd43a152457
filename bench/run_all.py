"""Run every benchmark of bench/; exit non-zero when any target is missed (``make bench``)."""

from pathlib import Path
import subprocess
import sys

SCRIPTS = ('bench_batch.py', 'bench_fast.py', 'bench_sweep.py', 'bench_graph.py',
           'bench_realtime.py')


def main():
    here = Path(__file__).resolve().parent
    failed = []
    for name in SCRIPTS:
        print(f'== {name}', flush=True)
        result = subprocess.run([sys.executable, str(here / name)])
        if result.returncode != 0:
            failed.append(name)
    print('== summary')
    for name in SCRIPTS:
        print(f'{name:<20} {"MISSED" if name in failed else "met"}')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
