"""PMTiles archives: round trip, metadata, atomic writes, corrupt files."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import textwrap

import pytest
from pmtiles.tile import zxy_to_tileid

from shadowmatch.core.errors import ArchiveError
from shadowmatch.core.tiles.archive import ArchiveReader, ArchiveWriter, etag_of
from shadowmatch.core.tiles.tileformat import decode_tile, encode_tile
from shadowmatch.core.tiles.tiling import TileId, TileScheme

from .tilesamples import canyon_tile, sample_metadata, write_sample_archive


def test_round_trip(tmp_path):
    path = tmp_path / "a.pmtiles"
    tiles = write_sample_archive(path)
    with ArchiveReader(path) as r:
        assert len(r) == 3
        assert set(r.tile_ids()) == set(tiles)
        assert r.tile_ids() == sorted(tiles, key=lambda t: zxy_to_tileid(*t))  # Hilbert order
        assert r.metadata["name"] == "test" and r.scheme == TileScheme(19, 8)
        for t in tiles:
            p = r.get_payload(t)
            assert p is not None and decode_tile(p).tile == t
        assert r.get_payload(TileId(19, 1, 1)) is None
        assert r.get_decoded(TileId(19, 1, 1)) is None
        d1 = r.get_decoded(tiles[0])
        d2 = r.get_decoded(tiles[0])
        assert d1 is d2 and r.cache_hits == 1
        assert TileId(19, 428425, 228811) in r and (5, 99, 99) not in r and "x" not in r
    assert path.read_bytes()[:7] == b"PMTiles"


def test_bounded_lru(tmp_path):
    path = tmp_path / "a.pmtiles"
    tiles = write_sample_archive(path, n_tiles=4)
    with ArchiveReader(path, cache_tiles=2) as r:
        for t in tiles:
            r.get_decoded(t)
        assert len(r._cache) == 2 and r.cache_misses == 4


def test_metadata_required(tmp_path):
    with pytest.raises(ArchiveError, match="build_id"):
        ArchiveWriter(tmp_path / "x.pmtiles", {k: v for k, v in sample_metadata(TileScheme(19, 8), (0, 0, 1, 1)).items()
                                               if k != "build_id"})


def test_writer_checks_payloads(tmp_path):
    w = ArchiveWriter(tmp_path / "x.pmtiles", sample_metadata(TileScheme(19, 8), (0, 0, 1, 1)))
    with pytest.raises(ArchiveError, match="refusing"):
        w.add_tile(TileId(19, 428425, 228811), b"garbage")
    p = encode_tile(canyon_tile())
    with pytest.raises(ArchiveError, match="not 19"):
        w.add_tile(TileId(19, 1, 1), p)
    w.add_tile(TileId(19, 428425, 228811), p)
    with pytest.raises(ArchiveError, match="twice"):
        w.add_tile(TileId(19, 428425, 228811), p)
    w.abort()
    assert not (tmp_path / "x.pmtiles").exists()


def test_failed_write_leaves_old_file_and_no_temp(tmp_path):
    path = tmp_path / "a.pmtiles"
    write_sample_archive(path)
    before = path.read_bytes()
    with pytest.raises(RuntimeError):
        with ArchiveWriter(path, sample_metadata(TileScheme(19, 8), (0, 0, 1, 1))) as w:
            w.add_tile(TileId(19, 428425, 228811), encode_tile(canyon_tile()))
            raise RuntimeError("interrupted")
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["a.pmtiles"]


class _FullDiskSpool:
    """The writer's spool on a full disk: writing fails, and so does closing (Python flushes a buffered file's
    pending bytes when it is closed). A mock at the edge: tests/worker/test_drills.py fills a real tmpfs."""

    def __init__(self) -> None:
        self.closed = False

    def write(self, data: bytes) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    def close(self) -> None:
        self.closed = True
        raise OSError(errno.ENOSPC, "No space left on device")


def test_full_disk_while_spooling_is_an_archive_error_even_when_closing_the_spool_fails(tmp_path):
    w = ArchiveWriter(tmp_path / "x.pmtiles", sample_metadata(TileScheme(19, 8), (0, 0, 1, 1)))
    w._spool.close()
    w._spool = spool = _FullDiskSpool()  # type: ignore[assignment]
    with pytest.raises(ArchiveError, match="the disk is full"):
        w.add_tile(TileId(19, 428425, 228811), encode_tile(canyon_tile()))
    assert spool.closed
    w.abort()  # again: nothing left to drop, no error
    assert list(tmp_path.iterdir()) == []


def test_killed_writer_never_leaves_a_valid_looking_file(tmp_path):
    """SIGKILL in the middle of close(): the target does not exist, only a temp file may remain."""
    path = tmp_path / "k.pmtiles"
    code = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(os.path.dirname(os.path.dirname(__file__)))!r})
        from core.tilesamples import canyon_tile, sample_metadata
        from shadowmatch.core.tiles.archive import ArchiveWriter
        from shadowmatch.core.tiles.tileformat import encode_tile
        from shadowmatch.core.tiles.tiling import TileId, TileScheme
        import pmtiles.writer as pw
        orig = pw.Writer.finalize
        def killed(self, *a, **k):
            self.f.write(b"PMTiles\\x03partial")
            self.f.flush()
            os.kill(os.getpid(), 9)
        pw.Writer.finalize = killed
        w = ArchiveWriter({str(path)!r}, sample_metadata(TileScheme(19, 8), (0, 0, 1, 1)))
        w.add_tile(TileId(19, 428425, 228811), encode_tile(canyon_tile()))
        w.close()
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True)
    assert proc.returncode == -9, proc.stderr.decode()
    assert not path.exists()


@pytest.mark.parametrize("content", [b"", b"not an archive at all" * 10, b"PMTiles\x03" + bytes(200)])
def test_reader_rejects_garbage(tmp_path, content):
    p = tmp_path / "g.pmtiles"
    p.write_bytes(content)
    with pytest.raises(ArchiveError):
        ArchiveReader(p)


def test_reader_missing_file(tmp_path):
    with pytest.raises(ArchiveError, match="cannot open"):
        ArchiveReader(tmp_path / "nope.pmtiles")


def test_etag_is_strong_and_content_addressed():
    a = etag_of(b"abc")
    assert a.startswith('"') and a.endswith('"') and not a.startswith('W/')
    assert a == etag_of(b"abc") != etag_of(b"abd")


# --- damaged archives: the archive error naming the file and the part (reliability issue, item 3) -------


def _sections(path):
    from pmtiles.tile import deserialize_header

    h = deserialize_header(path.read_bytes()[:127])
    return {"root directory": (h["root_offset"], h["root_length"]),
            "metadata": (h["metadata_offset"], h["metadata_length"])}


@pytest.mark.parametrize("part", ["root directory", "metadata"])
def test_flipped_bit_in_directory_or_metadata_is_an_archive_error(tmp_path, part, capsys):
    """A flip inside the gzip stream used to escape as a raw zlib.error from inspect, skymask and serve."""
    path = tmp_path / "a.pmtiles"
    write_sample_archive(path)
    off, n = _sections(path)[part]
    data = bytearray(path.read_bytes())
    data[off + n // 2] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(ArchiveError) as ei:
        ArchiveReader(path)
    msg = str(ei.value)
    assert str(path) in msg and part in msg, msg
    from shadowmatch.cli import main

    assert main(["inspect", str(path)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and part in err and str(path) in err


@pytest.mark.parametrize("cut", [100, 130, -10])
def test_truncated_archive_names_the_part(tmp_path, cut):
    path = tmp_path / "a.pmtiles"
    write_sample_archive(path)
    data = path.read_bytes()
    path.write_bytes(data[:cut])
    with pytest.raises(ArchiveError, match="header") as ei:
        ArchiveReader(path)
    assert str(path) in str(ei.value)


@pytest.mark.parametrize("key, value, needle", [
    ("zoom", "19", "zoom must be an integer"), ("points_per_side", 0, "points_per_side"),
    ("bounds", [0, 0, 1, 100], "bounds"), ("bounds", [10, 0, 5, 1], "bounds"),
    ("grid_spacing_m", -1.0, "grid_spacing_m"), ("format_version", 4, "version 4 is not supported"),
    ("build_id", 7, "build_id"),
])
def test_metadata_of_the_wrong_type_is_an_archive_error(tmp_path, key, value, needle):
    meta = sample_metadata(TileScheme(19, 8), (114.17, 22.29, 114.18, 22.30))
    path = tmp_path / "a.pmtiles"
    w = ArchiveWriter(path, meta)
    w.add_tile(TileId(19, 428425, 228811), encode_tile(canyon_tile()))
    w.metadata[key] = value  # as a foreign or damaged writer might have left it
    w.close()
    with pytest.raises(ArchiveError, match="metadata") as ei:
        ArchiveReader(path)
    assert needle in str(ei.value) and str(path) in str(ei.value)


def test_directory_entries_are_checked(tmp_path):
    """Entries outside the tile data or at another zoom, and runs beyond any archive, are refused at open."""
    from pmtiles.tile import Entry, serialize_directory

    from shadowmatch.core.tiles.archive import _Corrupt, _directory_entries

    data = gzip_decompress(serialize_directory([Entry(5, 0, 10, 1), Entry(9, 10, 10, 1)]))
    assert _directory_entries(data, "root directory") == [(5, 0, 10, 1), (9, 10, 10, 1)]
    with pytest.raises(_Corrupt, match="ends"):
        _directory_entries(data[:-1], "root directory")
    with pytest.raises(_Corrupt, match="claims"):
        _directory_entries(bytes([0xFF, 0x7F]), "root directory")
    path = tmp_path / "a.pmtiles"
    write_sample_archive(path)
    h_off, h_len = _sections(path)["root directory"]
    raw = bytearray(path.read_bytes())
    # a run of 2**40 tiles in the root directory: refused, not expanded
    entries = _directory_entries(gzip_decompress(bytes(raw[h_off:h_off + h_len])), "root directory")
    big = serialize_directory([Entry(t, o, n, (1 << 40) if i == 0 else r) for i, (t, o, n, r) in enumerate(entries)])
    patched = _with_root(bytes(raw), big)
    path.write_bytes(patched)
    with pytest.raises(ArchiveError, match=r"root directory.*(not at the metadata's zoom|more than)"):
        ArchiveReader(path)


def gzip_decompress(b):
    import gzip

    return gzip.decompress(b)


def _with_root(data: bytes, root: bytes) -> bytes:
    """The archive with another root directory appended at its end and the header pointing to it."""
    return data[:8] + (len(data)).to_bytes(8, "little") + len(root).to_bytes(8, "little") + data[24:] + root
