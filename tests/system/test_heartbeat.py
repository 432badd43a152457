"""tools/heartbeat.py: the install steps' runner passes the output on, says when the command
is silent, and keeps its exit status."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HEARTBEAT = REPO / 'tools' / 'heartbeat.py'


def heartbeat(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(HEARTBEAT), *args], capture_output=True,
                          text=True, timeout=120)


def test_output_passes_and_a_silence_is_said_and_the_status_kept() -> None:
    child = ('import sys, time; print("first"); time.sleep(1.5); print("second", file=sys.stderr);'
             ' sys.exit(3)')
    result = heartbeat('--every', '0.3', '--', sys.executable, '-c', child)
    assert result.returncode == 3, result
    lines = result.stdout.splitlines()
    assert lines[0] == 'first' and lines[-1] == 'second', lines
    between = lines[1:-1]
    assert between and all(line.startswith('  ... still running, ') for line in between), lines


def test_a_command_that_talks_gets_no_heartbeat() -> None:
    result = heartbeat('--every', '60', '--', sys.executable, '-c', 'print("a"); print("b")')
    assert (result.returncode, result.stdout) == (0, 'a\nb\n')


def test_bad_use_is_refused() -> None:
    assert heartbeat().returncode == 2
    refused = heartbeat('--every', '0', '--', 'true')
    assert refused.returncode == 2 and '--every 0.0 refused' in refused.stderr
    missing = heartbeat('--', str(REPO / 'no such program'))
    assert missing.returncode == 127 and 'cannot run' in missing.stderr
