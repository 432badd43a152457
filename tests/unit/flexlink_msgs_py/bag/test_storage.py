"""flexlink_msgs_py.bag.storage without nodes: the storage files as rosbag2 writes them."""

import pytest

from support.bag_steps import CUSTOM, steps, write_steps
import yaml

pytest.importorskip('rclpy')

from flexlink_msgs_py.bag import io as bag  # noqa: E402


def test_sqlite3_files_as_rosbag2_writes_them(tmp_path):
    import sqlite3
    messages = steps(120)
    path = tmp_path / 'run'
    write_steps(path, 'sqlite3', messages)
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    for name in meta['relative_file_paths']:
        con = sqlite3.connect(f'file:{path / name}?mode=ro', uri=True)
        try:
            assert con.execute('SELECT ros_distro FROM schema').fetchall() == [('jazzy',)]
            (text,) = con.execute('SELECT metadata FROM metadata').fetchone()
            topics = con.execute('SELECT name, type_description_hash FROM topics').fetchall()
        finally:
            con.close()
        embedded = yaml.safe_load(text)
        assert embedded['relative_file_paths'][-1] == name
        assert embedded['ros_distro'] == 'jazzy'
        assert all(n.startswith('/') and h.startswith('RIHS01_') for n, h in topics)


def test_sqlite3_commits_as_it_grows(tmp_path, monkeypatch):
    """Rows of the open chunk are committed every SQLITE_COMMIT_MESSAGES (and on flush)."""
    import sqlite3
    # no flush by wall time while writing (a loaded machine took 0.2 s for the first rows,
    # flushed, and the count of rows since the last commit started again)
    monkeypatch.setattr(bag, 'FLUSH_PERIOD_S', float('inf'))
    messages = steps(bag.SQLITE_COMMIT_MESSAGES // 2)        # 2 x that many messages
    path = tmp_path / 'run'
    writer = bag.open_writer(path, 'sqlite3', CUSTOM, split_period_ns=0)
    for topic, t_ns, data in messages[:bag.SQLITE_COMMIT_MESSAGES + 10]:
        writer.write(topic, t_ns, data)
    file = writer._writer.storage.path

    def committed():
        con = sqlite3.connect(f'file:{file}?mode=ro', uri=True)
        try:
            return con.execute('SELECT COUNT(*) FROM messages').fetchone()[0]
        finally:
            con.close()

    assert committed() >= bag.SQLITE_COMMIT_MESSAGES
    writer.flush()
    assert committed() == bag.SQLITE_COMMIT_MESSAGES + 10
    writer.close()


def test_every_mcap_chunk_carries_the_crc_of_its_records(tmp_path):
    # rosbags writes 0 ("not computed"); the storage fills in the CRC-32 of the records
    from binascii import crc32
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader
    path = tmp_path / 'run'
    write_steps(path, 'mcap', steps(120))
    chunks = 0
    for file in sorted(path.glob('*.mcap')):
        with open(file, 'rb') as stream:
            for record in StreamReader(stream, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    assert record.compression == ''
                    assert record.uncompressed_size == len(record.data)
                    assert record.uncompressed_crc == crc32(record.data) != 0
                    chunks += 1
    assert chunks >= 3  # 120 steps of 1 ms in files of 50 ms
