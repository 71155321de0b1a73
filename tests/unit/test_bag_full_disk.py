"""A full disk while recording: the bag is closed as far as it got, and says so.

ENOSPC is injected at the file layer here (the writer's file refuses bytes past a quota,
as a full filesystem does); ``tests/integration/test_record_full_disk.py`` fills a real
(tmpfs) filesystem under ``simulate --record``.
"""

from __future__ import annotations

import errno
from pathlib import Path
from typing import Any

import pytest
import yaml

from regen_suspension.bag import (
    NS_PER_S,
    BagError,
    BagReader,
    BagWriteError,
    BagWriter,
    StorageOptions,
    recover_bag,
)
from regen_suspension.bag import recovery as recovery_module
from regen_suspension.bag import writer as writer_module

T = 10_000_000  # 10 ms between messages


class QuotaFile:
    """A file that takes ``quota`` bytes, then fails every write with ENOSPC."""

    def __init__(self, f: Any, quota: int) -> None:
        self._f = f
        self._left = quota

    def write(self, data: bytes) -> int:
        if len(data) > self._left:
            self._f.write(bytes(data[: self._left]))  # a full disk takes what fits
            self._left = 0
            raise OSError(errno.ENOSPC, "No space left on device")
        self._left -= len(data)
        return int(self._f.write(data))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)

    def __enter__(self) -> QuotaFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self._f.close()


def quota_open(quota: int) -> Any:
    def fake_open(path: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        return QuotaFile(open(path, mode, *args, **kwargs), quota)

    return fake_open


def record_until_full(bag: Path) -> tuple[BagWriter, list[bytes], BagWriteError]:
    w = BagWriter(bag, StorageOptions(flush_period_s=0.5))
    cid = w.add_topic("/a", "std_msgs/msg/String")
    sent = []
    for k in range(10_000):
        data = k.to_bytes(4, "little") * 50
        try:
            w.write(cid, k * T, data)
        except BagWriteError as exc:
            return w, sent, exc
        sent.append(data)
    raise AssertionError("the quota was never reached")


def test_full_disk_closes_the_bag_where_the_last_flush_ended(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(writer_module, "open", quota_open(300_000), raising=False)
    bag = tmp_path / "b"
    w, sent, exc = record_until_full(bag)
    assert "No space left on device writing" in str(exc)
    stopped_ns = (len(sent)) * T
    line = w.salvage()
    assert "\n" not in line
    assert "recording stopped at" in line and "is closed with what reached the disk" in line
    with pytest.raises(BagWriteError, match="closed with what reached the disk"):
        w.write(1, stopped_ns, b"late")
    with pytest.raises(BagWriteError) as closing:
        w.close()
    assert str(closing.value) == line  # the same one line, however it is asked
    with BagReader(bag) as r:
        assert r.complete and r.problems == []
        got = [m.data for m in r.messages()]
        kept_ns = r.end_ns
    assert got == sent[: len(got)], "the bag holds a prefix of what was written"
    assert stopped_ns - kept_ns <= NS_PER_S // 2 + T, "more than the flush period lost"
    assert f"{len(got)} messages" in line
    assert w.message_counts == {"/a": len(got)}
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == len(got)


def test_no_room_even_for_the_summary_leaves_a_recoverable_cut(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(writer_module, "open", quota_open(300_000), raising=False)
    monkeypatch.setattr(recovery_module, "open", quota_open(0), raising=False)
    bag = tmp_path / "b"
    w, sent, _exc = record_until_full(bag)
    line = w.salvage()
    assert "could not be closed (no room for its summary: No space left on device)" in line
    assert f"`record --recover {bag}`" in line
    with BagReader(bag) as r:
        assert not r.complete
        assert not [p for p in r.problems if "cut inside" in p], "not cut at a record boundary"
        got = [m.data for m in r.messages()]
    assert len(got) > 0 and got == sent[: len(got)]
    monkeypatch.undo()
    report = recover_bag(bag)
    assert report.message_counts == {"/a": len(got)}
    with BagReader(bag) as r:
        assert r.complete and [m.data for m in r.messages()] == got


def test_a_full_disk_at_close_is_the_same_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    files: list[QuotaFile] = []

    def fake_open(path: Any, mode: str = "r") -> QuotaFile:
        files.append(QuotaFile(open(path, mode), 10**9))  # noqa: SIM115
        return files[-1]

    monkeypatch.setattr(writer_module, "open", fake_open, raising=False)
    bag = tmp_path / "b"
    w = BagWriter(bag)
    cid = w.add_topic("/a", "std_msgs/msg/String")
    for k in range(20):
        w.write(cid, k * T, b"x" * 100)
    w.flush()
    files[0]._left = 0  # the disk fills: the summary does not fit
    with pytest.raises(BagError, match=r"stopped at 0.190 s sim time; the bag .* is closed"):
        w.close()
    with BagReader(bag) as r:
        assert r.complete and r.message_count == 20
