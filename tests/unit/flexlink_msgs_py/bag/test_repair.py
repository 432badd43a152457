"""flexlink_msgs_py.bag.repair without nodes: check and repair of a bag after a crash."""

import os
from pathlib import Path
import shutil

import pytest

from support.bag_steps import (
    by_topic, CUSTOM, PERIOD_NS, raw_by_contract_name, STEP_NS, steps, write_steps)
import yaml

pytest.importorskip('rclpy')

from flexlink_msgs_py.bag import io as bag  # noqa: E402
from flexlink_msgs_py.bag.repair import check_bag  # noqa: E402


def _crash(path, storage, messages):
    """Write without closing and abandon the writer as a SIGKILL would."""
    writer = write_steps(path, storage, messages, close=False)
    mcap = writer._writer.storage
    if storage == 'mcap':
        mcap.close_chunk()        # flush the buffered records, then cut the file short
        mcap.bio.flush()
        size = mcap.bio.tell()
        mcap.bio.close()
        os.truncate(mcap.path, size - 40)
    else:
        mcap.conn.close()         # uncommitted: the open chunk's rows are gone
    return writer


@pytest.mark.parametrize('storage', sorted(bag.STORAGES))
@pytest.mark.parametrize('lose_metadata', [False, True])
def test_repair_after_crash(tmp_path, storage, lose_metadata):
    messages = steps(230)
    path = tmp_path / 'run'
    writer = _crash(path, storage, messages)
    complete = writer.chunk_count
    assert complete == 4
    # metadata.yaml as left by the crash lists exactly the complete chunks and reads
    assert sum(1 for _ in bag.iter_raw(path)) == sum(c['count'] for c in writer._chunks)
    if lose_metadata:
        (path / 'metadata.yaml').unlink()
    before = {p.name: p.stat().st_size for p in path.rglob('*') if p.is_file()
              and p.name != 'metadata.yaml'}
    report = bag.repair_bag(path)
    assert len(report['complete']) == complete
    assert report['damaged']
    assert bag.bag_custom_data(path) == CUSTOM
    got = raw_by_contract_name(path)
    sent = by_topic(messages)
    boundary = complete * PERIOD_NS
    for topic, items in sent.items():
        received = got.get(topic, [])
        assert received == items[:len(received)]
        # everything before the open chunk survives; at most one chunk period is lost
        assert len(received) >= boundary // STEP_NS
    if storage == 'mcap':
        assert report['salvaged'], report    # most of the truncated chunk was recovered
    # nothing was destroyed: every old file still exists (damaged ones renamed)
    after = {p.name: p.stat().st_size for p in path.rglob('*') if p.is_file()}
    for name, size in before.items():
        kept = name if name in after else f'{name}.damaged'
        assert after[kept] == size, name
    assert report['message_count'] == sum(len(v) for v in got.values())
    # repairing a repaired bag changes nothing
    again = bag.repair_bag(path)
    assert again['message_count'] == report['message_count']
    assert not again['damaged']


def test_repair_complete_bag_without_metadata(tmp_path):
    messages = steps(120)
    path = tmp_path / 'run'
    write_steps(path, 'mcap', messages)
    shutil.copy(path / 'metadata.yaml', tmp_path / 'orig.yaml')
    (path / 'metadata.yaml').unlink()
    report = bag.repair_bag(path)
    assert not report['damaged'] and report['message_count'] == len(messages)
    assert raw_by_contract_name(path) == by_topic(messages)
    assert bag.bag_custom_data(path) == CUSTOM
    assert Path(tmp_path / 'orig.yaml').exists()


def test_check_bag_names_a_missing_file_and_a_wrong_count(tmp_path):
    path = tmp_path / 'run'
    write_steps(path, 'mcap', steps(120))
    assert check_bag(path) == []
    meta_file = path / 'metadata.yaml'
    meta = yaml.safe_load(meta_file.read_text())
    info = meta['rosbag2_bagfile_information']
    first, second = info['relative_file_paths'][:2]
    counted = info['files'][0]['message_count']
    info['files'][0]['message_count'] = counted + 3
    meta_file.write_text(yaml.safe_dump(meta))
    assert check_bag(path) == [f'{first}: {counted} messages, metadata.yaml says {counted + 3}']
    (path / second).unlink()
    assert check_bag(path) == [f'{first}: {counted} messages, metadata.yaml says {counted + 3}',
                               f'{second}: missing']
