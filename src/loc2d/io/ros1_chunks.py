"""A minimal sequential reader of ROS 1 bags (format 2.0) that reads only what it yields.

rosbags' reader loads every chunk's message index when it opens a bag (for the Intel bag, with its many
small messages in bz2 chunks, that index is a third of the file). Streaming a bag front to back needs
none of it: this reader takes the connection and chunk-info records at the end of the file (a few kB),
then reads and decompresses the chunks in file order as the caller iterates, yielding the messages of
the chosen connections in recording order. Messages are decoded by a rosbags typestore.

Record layout (ROS bag format 2.0): ``uint32 header_len, header, uint32 data_len, data``; the header is
a sequence of ``uint32 field_len, name=value`` fields, ``op`` naming the record kind.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from loc2d.errors import LogFormatError

__all__ = ["MAGIC", "Ros1Bag", "Ros1Connection"]

MAGIC = b"#ROSBAG V2.0\n"
_OP_MESSAGE, _OP_CHUNK = 0x02, 0x05


@dataclass(frozen=True)
class Ros1Connection:
    """A connection of a ROS 1 bag: id, topic, message type (``pkg/msg/Name``), definition, count."""

    id: int
    topic: str
    msgtype: str
    msgdef: str
    msgcount: int


def _fields(header: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(header):
        (n,) = struct.unpack_from("<I", header, pos)
        name, _, value = header[pos + 4 : pos + 4 + n].partition(b"=")
        out[name.decode("ascii", "replace")] = value
        pos += 4 + n
    return out


def _ros2_type(ros1_type: str) -> str:
    pkg, _, name = ros1_type.partition("/")
    return f"{pkg}/msg/{name}" if "/msg/" not in ros1_type else ros1_type


def _decompressor(kind: str, path: Path) -> Any:
    if kind == "none":
        return bytes
    if kind == "bz2":
        return bz2.decompress
    if kind == "lz4":
        try:
            import lz4.frame  # type: ignore[import-untyped]
        except ImportError:  # pragma: no cover (installed with rosbags)
            raise LogFormatError(str(path), None, None, "lz4-compressed bag: pip install lz4") from None
        return lz4.frame.decompress
    raise LogFormatError(str(path), None, None, f"unknown chunk compression {kind!r}")


class Ros1Bag:
    """An open ROS 1 bag: ``connections``, ``messages(connections=...)``, ``deserialize``, ``close``."""

    is2 = False

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fh: IO[bytes] = path.open("rb")
        try:
            self._open()
            self.store = self._typestore()
        except (struct.error, KeyError, ValueError, OSError) as exc:
            self.fh.close()
            raise LogFormatError(str(path), None, None, f"not a readable ROS bag: {exc}") from None
        except BaseException:
            self.fh.close()
            raise

    def _record(self) -> tuple[dict[str, bytes], bytes]:
        (n,) = struct.unpack("<I", self.fh.read(4))
        header = _fields(self.fh.read(n))
        (m,) = struct.unpack("<I", self.fh.read(4))
        return header, self.fh.read(m)

    def _open(self) -> None:
        if self.fh.read(len(MAGIC)) != MAGIC:
            raise ValueError("no '#ROSBAG V2.0' header")
        head, _ = self._record()
        index_pos = struct.unpack("<Q", head["index_pos"])[0]
        n_conn = struct.unpack("<I", head["conn_count"])[0]
        n_chunk = struct.unpack("<I", head["chunk_count"])[0]
        if index_pos == 0:
            raise ValueError("the bag is not indexed (rosbag reindex it)")
        self.fh.seek(index_pos)
        conns: list[tuple[int, str, str, str]] = []
        for _ in range(n_conn):
            h, data = self._record()
            d = _fields(data)
            conns.append(
                (
                    struct.unpack("<I", h["conn"])[0],
                    h["topic"].decode(),
                    _ros2_type(d["type"].decode()),
                    d.get("message_definition", b"").decode(),
                )
            )
        self.chunks: list[tuple[int, dict[int, int]]] = []
        for _ in range(n_chunk):
            h, data = self._record()
            pos = struct.unpack("<Q", h["chunk_pos"])[0]
            counts = dict(struct.iter_unpack("<II", data))
            self.chunks.append((pos, counts))
        self.chunks.sort()
        total: dict[int, int] = {}
        for _, counts in self.chunks:
            for cid, k in counts.items():
                total[cid] = total.get(cid, 0) + k
        self.connections = [Ros1Connection(c, t, m, d, total.get(c, 0)) for c, t, m, d in conns]

    def _typestore(self) -> Any:
        """A typestore with the bag's own message definitions (as rosbags' reader builds it: a ROS 1
        ``std_msgs/Header`` has ``seq``, unlike the ROS 2 one)."""
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        types: dict[str, Any] = {}
        for c in self.connections:
            if c.msgdef:
                types.update(get_types_from_msg(c.msgdef, c.msgtype))
        store = get_typestore(Stores.EMPTY if types else Stores.ROS1_NOETIC)
        store.register(types)
        return store

    def messages(
        self, connections: Sequence[Ros1Connection] | None = None
    ) -> Iterator[tuple[Ros1Connection, int, memoryview]]:
        """``(connection, bag time [ns], serialized message)`` in recording order, reading only the
        chunks that hold one of ``connections`` (all by default) and only as far as iterated."""
        wanted = {c.id: c for c in (self.connections if connections is None else connections)}
        for pos, counts in self.chunks:
            if not any(cid in wanted for cid in counts):
                continue
            self.fh.seek(pos)
            h, data = self._record()
            if h.get("op") != bytes([_OP_CHUNK]):
                raise LogFormatError(str(self.path), None, None, f"no chunk record at byte {pos}")
            raw = memoryview(_decompressor(h["compression"].decode(), self.path)(data))
            yield from self._chunk_messages(raw, wanted)

    @staticmethod
    def _chunk_messages(
        raw: memoryview, wanted: dict[int, Ros1Connection]
    ) -> Iterator[tuple[Ros1Connection, int, memoryview]]:
        pos = 0
        while pos + 4 <= len(raw):
            (n,) = struct.unpack_from("<I", raw, pos)
            header = _fields(bytes(raw[pos + 4 : pos + 4 + n]))
            pos += 4 + n
            (m,) = struct.unpack_from("<I", raw, pos)
            pos += 4
            if header.get("op") == bytes([_OP_MESSAGE]):
                conn = wanted.get(struct.unpack("<I", header["conn"])[0])
                if conn is not None:
                    sec, nsec = struct.unpack("<II", header["time"])
                    yield conn, sec * 1_000_000_000 + nsec, raw[pos : pos + m]
            pos += m

    def deserialize(self, raw: bytes | memoryview, msgtype: str) -> Any:
        """Decode a serialized ROS 1 message of ``msgtype``."""
        return self.store.deserialize_ros1(bytes(raw), msgtype)

    def close(self) -> None:
        self.fh.close()
