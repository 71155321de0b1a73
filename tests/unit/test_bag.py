"""Bags without ROS traffic: the rosbag2/MCAP format, other readers, damage and recovery."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState, PointCloud2

from regen_graph import graph
from regen_suspension.bag import (
    MCAP_MAGIC,
    BagError,
    BagReader,
    BagWriter,
    McapFileWriter,
    StorageOptions,
    leading_stamp_reader,
    message_definition,
    parse_topic_list,
    qos_profile_dict,
    recover_bag,
)

T = 20_000_000  # block period (ns)
DT = 1_000_000
POINTCLOUD = "sensor_msgs/msg/PointCloud2"
JOINTSTATE = "sensor_msgs/msg/JointState"


TS = get_typestore(Stores.ROS2_JAZZY)


def exact_cdr(msg: PointCloud2 | JointState) -> bytes:
    """The CDR bytes DDS would carry for an rclpy message.

    Not ``rclpy.serialization.serialize_message``: on Jazzy its buffer has the size of the
    type support's estimate, with stray bytes after the message (and unset padding), which
    a strict reader (rosbags) refuses. rosbags' serializer writes the exact bytes.
    """
    stamp = TS.types["builtin_interfaces/msg/Time"](
        sec=msg.header.stamp.sec, nanosec=msg.header.stamp.nanosec
    )
    header = TS.types["std_msgs/msg/Header"](stamp=stamp, frame_id="")
    if isinstance(msg, PointCloud2):
        field_t = TS.types["sensor_msgs/msg/PointField"]
        out = TS.types[POINTCLOUD](
            header=header,
            height=msg.height,
            width=msg.width,
            fields=[field_t(f.name, f.offset, f.datatype, f.count) for f in msg.fields],
            is_bigendian=False,
            point_step=msg.point_step,
            row_step=msg.row_step,
            data=np.frombuffer(bytes(msg.data), dtype=np.uint8),
            is_dense=True,
        )
        return bytes(TS.serialize_cdr(out, POINTCLOUD))
    empty = np.zeros(0, dtype=np.float64)
    out = TS.types[JOINTSTATE](
        header=header,
        name=list(msg.name),
        position=np.asarray(msg.position, dtype=np.float64),
        velocity=empty,
        effort=empty,
    )
    return bytes(TS.serialize_cdr(out, JOINTSTATE))


def road(k: int) -> bytes:
    data = np.column_stack([np.full(20, k * 1e-3), np.arange(20.0), np.zeros((20, 3))])
    return exact_cdr(graph.pack_block(k * T, DT, graph.ROAD_CHANNELS, data))


def conv(k: int) -> bytes:
    values = [float(k % 3)] + [k * 0.5] * (len(graph.CONVERTER_CHANNELS) - 1)
    return exact_cdr(graph.pack_record(k * T, graph.CONVERTER_CHANNELS, values))


def string_cdr(text: str) -> bytes:
    return bytes(
        TS.serialize_cdr(TS.types["std_msgs/msg/String"](data=text), "std_msgs/msg/String")
    )


def write_bag(
    path: Path, n: int = 100, options: StorageOptions | None = None, close: bool = True
) -> tuple[BagWriter, dict[str, list[tuple[int, bytes]]]]:
    """A bag of n road blocks, n converter records and a mode string every 25 blocks."""
    w = BagWriter(path, options)
    qos = [qos_profile_dict()]
    cr = w.add_topic("/road/profile", POINTCLOUD, qos)
    cc = w.add_topic("/converter/state", JOINTSTATE, qos)
    cm = w.add_topic("/harvest/mode", "std_msgs/msg/String", qos)
    sent: dict[str, list[tuple[int, bytes]]] = {"/road/profile": [], "/converter/state": []}
    sent["/harvest/mode"] = []
    for k in range(n):
        r, c = road(k), conv(k)
        w.write(cr, k * T, r)
        sent["/road/profile"].append((k * T, r))
        w.write(cc, k * T, c)
        sent["/converter/state"].append((k * T, c))
        if k % 25 == 0:
            b = string_cdr(f"mode{k}")
            w.write(cm, k * T, b)
            sent["/harvest/mode"].append((k * T, b))
    if close:
        w.close()
    return w, sent


def test_metadata_is_rosbag2_v9(tmp_path: Path) -> None:
    bag = tmp_path / "run"
    write_bag(bag, 50)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["run_0.mcap"]
    assert info["message_count"] == 50 + 50 + 2
    assert info["duration"] == {"nanoseconds": 49 * T}
    assert info["starting_time"] == {"nanoseconds_since_epoch": 0}
    assert info["files"][0]["path"] == "run_0.mcap"
    assert info["files"][0]["message_count"] == 102
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["ros_distro"] == "jazzy"
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    road_t = topics["/road/profile"]
    assert road_t["message_count"] == 50
    tm = road_t["topic_metadata"]
    assert tm["type"] == POINTCLOUD and tm["serialization_format"] == "cdr"
    assert tm["type_description_hash"] == message_definition(POINTCLOUD)[1]
    assert tm["type_description_hash"].startswith("RIHS01_")
    (q,) = tm["offered_qos_profiles"]
    assert q["reliability"] == "reliable" and q["durability"] == "transient_local"
    assert q["history"] == "keep_last" and q["depth"] == 1000
    assert set(q) == {
        "history",
        "depth",
        "reliability",
        "durability",
        "deadline",
        "lifespan",
        "liveliness",
        "liveliness_lease_duration",
        "avoid_ros_namespace_conventions",
    }
    assert q["deadline"] == {"sec": 0, "nsec": 0}


def test_reader_gives_every_message_in_log_time_order(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    w = BagWriter(bag, StorageOptions(flush_period_s=0.1))
    c = w.add_topic("/road/profile", POINTCLOUD)
    roads = [road(k) for k in range(60)]
    for k in range(60):
        w.write(c, k * T, roads[k])
    # a second topic written backwards: log times out of order within and across chunks
    c2 = w.add_topic("/converter/state", JOINTSTATE)
    for k in range(59, -1, -1):
        w.write(c2, k * T, conv(k))
    w.close()
    with BagReader(bag) as r:
        assert r.complete and r.problems == []
        msgs = list(r.messages())
        assert [m.log_time_ns for m in msgs] == sorted(m.log_time_ns for m in msgs)
        assert len(msgs) == 120
        assert [m.data for m in r.messages(["/road/profile"])] == roads
        assert r.topics["/converter/state"].message_count == 60
        assert r.start_ns == 0 and r.end_ns == 59 * T


def test_mcap_library_reads_and_decodes(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / "b"
    write_bag(bag, 40)
    with open(bag / "b_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 40 + 40 + 2
        schemas = {s.name: s for s in summary.schemas.values()}
        assert {s.encoding for s in schemas.values()} == {"ros2msg"}
        assert "MSG: sensor_msgs/PointField" in schemas[POINTCLOUD].data.decode()
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
            (q,) = yaml.safe_load(ch.metadata["offered_qos_profiles"])
            assert q["durability"] == "transient_local"
        n = 0
        for _s, _ch, msg, dec in reader.iter_decoded_messages(topics=["/converter/state"]):
            k = msg.log_time // T
            assert list(dec.name) == list(graph.CONVERTER_CHANNELS)
            assert dec.position[1] == pytest.approx(k * 0.5)
            assert dec.header.stamp.sec * 10**9 + dec.header.stamp.nanosec == msg.log_time
            n += 1
        assert n == 40
        road_msgs = list(reader.iter_decoded_messages(topics=["/road/profile"]))
        assert road_msgs[7][3].width == 20 and road_msgs[7][3].fields[1].name == "elevation_m"


def test_rosbags_anyreader_opens_it(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import ConnectionExtRosbag2, QosDurability
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / "b"
    write_bag(bag, 30)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        conns = {c.topic: c for c in r.connections}
        assert set(conns) == {"/road/profile", "/converter/state", "/harvest/mode"}
        assert conns["/road/profile"].msgcount == 30
        assert conns["/road/profile"].msgtype == POINTCLOUD
        ext = conns["/road/profile"].ext
        assert isinstance(ext, ConnectionExtRosbag2)
        (q,) = ext.offered_qos_profiles
        assert q.durability == QosDurability.TRANSIENT_LOCAL
        stamps = []
        for conn, t, raw in r.messages(connections=[conns["/converter/state"]]):
            msg: Any = r.deserialize(raw, conn.msgtype)
            stamps.append(t)
            assert msg.position[1] == pytest.approx(t // T * 0.5)
        assert stamps == [k * T for k in range(30)]


def test_rerun_loads_the_mcap(tmp_path: Path) -> None:
    import rerun.chunk as rc

    bag = tmp_path / "b"
    write_bag(bag, 30)
    reader = rc.McapReader(bag / "b_0.mcap")
    assert reader.info().message_count == 62
    rows: dict[str, int] = {}
    for chunk in reader.stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    # Rerun's ros2msg decoder turns JointState into position/velocity/effort series
    assert rows.get("/converter/state/position") == 30
    assert rows.get("/road/profile", 0) >= 30
    assert "/harvest/mode" in rows


def test_unclosed_file_is_readable_up_to_the_last_flush(tmp_path: Path) -> None:
    """The sim-time flush: a writer that is never closed (as after SIGKILL)."""
    path = tmp_path / "open.mcap"
    w = McapFileWriter(path, flush_period_ns=500_000_000)
    sid = w.add_schema(POINTCLOUD, "ros2msg", message_definition(POINTCLOUD)[0].encode())
    cid = w.add_channel("/road/profile", sid, "cdr", {})
    for k in range(int(2.3e9 // T)):  # 2.3 s of sim time
        w.write(cid, k * T, road(k))
    # not closed: the file holds what was flushed, readable without a summary
    with BagReader(path) as r:
        assert not r.complete
        times = [m.log_time_ns for m in r.messages()]
    assert times == [k * T for k in range(len(times))]
    last = times[-1]
    assert last >= 2.3e9 - T - 0.5e9 - T, "more than one flush period lost"
    assert len(times) < int(2.3e9 // T), "the open chunk cannot be in the file yet"
    w.abort()


def truncated_copy(src: Path, dst: Path, keep: int) -> Path:
    shutil.copytree(src, dst)
    (dst / "metadata.yaml").unlink()
    mcap = next(dst.glob("*.mcap"))
    target = dst / f"{dst.name}_0.mcap"
    mcap.rename(target)
    data = target.read_bytes()
    target.write_bytes(data[:keep])
    return dst


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record in an MCAP file."""
    data = path.read_bytes()
    pos = len(MCAP_MAGIC)
    out = []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append((pos, 9 + length))
        if op == 0x0F:
            break
        pos += 9 + length
    return out


@pytest.mark.parametrize("where", ["inside_chunk", "after_chunk", "inside_summary"])
def test_truncated_bag_is_read_and_recovered(tmp_path: Path, where: str) -> None:
    full = tmp_path / "full"
    _, sent = write_bag(full, 200, StorageOptions(flush_period_s=0.5))
    mcap = full / "full_0.mcap"
    chunks = chunk_offsets(mcap)
    assert len(chunks) >= 6
    off, length = chunks[4]
    keep = {
        "inside_chunk": off + length // 2,
        "after_chunk": off,
        "inside_summary": mcap.stat().st_size - 40,
    }[where]
    bag = truncated_copy(full, tmp_path / "cut", keep)
    with BagReader(bag) as r:
        assert not r.complete
        assert any("metadata.yaml" in p for p in r.problems)
        if where != "inside_summary":
            assert any("cut inside a chunk" in p or "no summary" in p for p in r.problems), (
                r.problems
            )
        readable = {t: [m.data for m in r.messages([t])] for t in r.topics}
    expected_n = 200 if where == "inside_summary" else None
    road_got = readable["/road/profile"]
    if expected_n is not None:
        assert len(road_got) == expected_n
    else:
        assert 0 < len(road_got) < 200
    # what is there is exactly the beginning of what was sent
    assert road_got == [d for _, d in sent["/road/profile"][: len(road_got)]]

    report = recover_bag(bag)
    assert not report.was_complete
    assert report.damaged_copy is not None and report.damaged_copy.exists()
    assert report.message_counts["/road/profile"] == len(road_got)
    assert (bag / "metadata.yaml").exists()
    with BagReader(bag) as r:
        assert r.complete and r.problems == []
        assert [m.data for m in r.messages(["/road/profile"])] == road_got
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as ar:
        assert sum(c.msgcount for c in ar.connections) == sum(report.message_counts.values())
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == sum(report.message_counts.values())


def test_corrupt_chunk_is_skipped_and_named(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    write_bag(bag, 200, StorageOptions(flush_period_s=0.5))
    mcap = bag / "b_0.mcap"
    off, length = chunk_offsets(mcap)[3]
    data = bytearray(mcap.read_bytes())
    data[off + length // 2] ^= 0xFF  # one flipped byte inside the chunk's records
    mcap.write_bytes(bytes(data))
    with BagReader(bag) as r:
        lost: list[str] = []
        got = [m.log_time_ns for m in r.messages(["/road/profile"], on_problem=lost.append)]
        assert len(lost) == 1 and "damaged" in lost[0] and f"byte {off}" in lost[0]
        assert "CRC" in lost[0]
        assert 150 < len(got) < 200  # the other chunks are all there
        assert got == sorted(got)
    report = recover_bag(bag)
    assert any("damaged" in p for p in report.problems)
    with BagReader(bag) as r:
        assert r.complete and r.topics["/road/profile"].message_count == len(got)


def test_recover_complete_bag_rewrites_metadata_only(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    write_bag(bag, 20)
    before = (bag / "b_0.mcap").read_bytes()
    (bag / "metadata.yaml").unlink()
    report = recover_bag(bag)
    assert report.was_complete and report.damaged_copy is None
    assert report.message_counts == {
        "/road/profile": 20,
        "/converter/state": 20,
        "/harvest/mode": 1,
    }
    assert (bag / "b_0.mcap").read_bytes() == before
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 41


def test_bad_inputs_give_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        BagReader(tmp_path / "nope")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match=r"no \.mcap file"):
        BagReader(tmp_path / "empty_dir")
    (tmp_path / "zero.mcap").write_bytes(b"")
    with pytest.raises(BagError, match="empty"):
        BagReader(tmp_path / "zero.mcap")
    (tmp_path / "text.mcap").write_bytes(b"hello, this is not a bag at all")
    with pytest.raises(BagError, match="not an MCAP file"):
        BagReader(tmp_path / "text.mcap")
    (tmp_path / "short.mcap").write_bytes(MCAP_MAGIC[:5])
    with pytest.raises(BagError, match="cut short"):
        BagReader(tmp_path / "short.mcap")
    bag = tmp_path / "b"
    write_bag(bag, 3)
    with BagReader(bag) as r, pytest.raises(BagError) as exc:
        r.check_topics(["/road/profile", "/nope"])
    assert "/nope" in str(exc.value)
    for t in ("/road/profile", "/converter/state", "/harvest/mode"):
        assert t in str(exc.value)
    with pytest.raises(BagError, match="not empty"):
        BagWriter(bag)
    with pytest.raises(BagError, match="flush_period_s"):
        StorageOptions(flush_period_s=2.0)
    with pytest.raises(BagError, match="compression"):
        StorageOptions(compression="bz2")
    with pytest.raises(BagError, match="no message definition"):
        message_definition("my_pkg/msg/Nope")
    with pytest.raises(BagError, match="not a topic name"):
        parse_topic_list("road/profile")
    assert parse_topic_list(["/a,/b", "/a"]) == ["/a", "/b"]


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_compressed_chunks_read_back(tmp_path: Path, compression: str) -> None:
    bag = tmp_path / "b"
    _, sent = write_bag(bag, 60, StorageOptions(compression=compression))
    with BagReader(bag) as r:
        assert [m.data for m in r.messages(["/road/profile"])] == [
            d for _, d in sent["/road/profile"]
        ]
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as ar:
        assert sum(c.msgcount for c in ar.connections) == 60 + 60 + 3


def test_leading_stamp_reader() -> None:
    read = leading_stamp_reader(POINTCLOUD)
    assert read is not None and read(road(7)) == 7 * T
    assert leading_stamp_reader(JOINTSTATE)(conv(3)) == 3 * T  # type: ignore[misc]
    clock_t = TS.types["rosgraph_msgs/msg/Clock"]
    time_t = TS.types["builtin_interfaces/msg/Time"]
    clock = bytes(TS.serialize_cdr(clock_t(time_t(1, 234_567_890)), "rosgraph_msgs/msg/Clock"))
    assert leading_stamp_reader("rosgraph_msgs/msg/Clock")(clock) == 1_234_567_890  # type: ignore[misc]
    assert leading_stamp_reader("std_msgs/msg/String") is None
    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", 5, 6) + b"\x00" * 8
    assert read(big_endian) == 5 * 10**9 + 6
    assert read(b"\x00\x01\x00\x00") is None
    msg = deserialize_message(road(2), PointCloud2)
    assert graph.from_time_msg(msg.header.stamp) == 2 * T
    assert deserialize_message(conv(2), JointState).position[1] == 1.0
