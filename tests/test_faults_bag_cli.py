"""``flexlink bag info|repair``: exit codes and the remains of a writer that never closed."""

import subprocess

from rclpy.serialization import serialize_message

from flexlink_msgs_py import bag, contract

from rosgraph import executable

STEP_NS = 1_000_000


def flexlink(*args):
    return subprocess.run([executable('flexlink'), *args], capture_output=True, text=True,
                          timeout=120)


def crashed_bag(path, steps):
    """A bag whose writer stopped without closing (what SIGKILL leaves)."""
    writer = bag.open_writer(path, 'mcap', {'note': 'crash'}, split_period_ns=100 * STEP_NS)
    for k in range(steps):
        data = serialize_message(contract.build_tip_state(k * STEP_NS, 0.001 * k, 0.0))
        writer.write(contract.TIP_STATE.name, k * STEP_NS, data)
    return writer  # never closed


def test_repair_then_info(tmp_path):
    path = tmp_path / 'bag'
    crashed_bag(path, 250)
    result = flexlink('bag', 'repair', str(path))
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'messages readable' in result.stdout
    info = flexlink('bag', 'info', str(path))
    assert info.returncode == 0, info.stderr
    assert 'tip_state' in info.stdout
    stamps = [contract.stamp_to_ns(m.header.stamp)
              for _, m in bag.read_bag(path)[contract.TIP_STATE.name]]
    # complete chunks kept; at most the open chunk (100 steps) lost
    assert stamps == [k * STEP_NS for k in range(len(stamps))] and len(stamps) >= 200


def test_exit_codes_for_bad_input(tmp_path):
    assert flexlink('bag', 'info', str(tmp_path / 'missing')).returncode == 2
    empty = tmp_path / 'empty'
    empty.mkdir()
    result = flexlink('bag', 'repair', str(empty))
    assert result.returncode == 2 and 'not a bag' in result.stderr
    assert not list(empty.iterdir())
    assert flexlink('bag', 'info', str(empty)).returncode == 2
