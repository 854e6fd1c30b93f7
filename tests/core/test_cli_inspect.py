"""``shadowmatch inspect``: summary, JSON, and --verify naming a corrupt tile."""

from __future__ import annotations

import json
import subprocess
import sys

from shadowmatch.cli import main

from ..core.tilesamples import write_sample_archive


def test_inspect_json(tmp_path, capsys):
    path = tmp_path / "a.pmtiles"
    write_sample_archive(path)
    assert main(["inspect", str(path), "--json", "--verify"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["tiles"] == 3 and info["outdoor_points"] == 48 and info["failures"] == []
    assert info["bytes_per_outdoor_boundary"] > 0
    assert info["metadata"]["format_version"] == 1
    assert main(["inspect", str(path)]) == 0
    assert "tile format 1" in capsys.readouterr().out


def test_inspect_verify_names_the_corrupt_tile(tmp_path):
    path = tmp_path / "a.pmtiles"
    write_sample_archive(path)
    data = bytearray(path.read_bytes())
    data[-30] ^= 0xFF  # inside the last tile's payload
    path.write_bytes(bytes(data))
    proc = subprocess.run([sys.executable, "-m", "shadowmatch.cli", "inspect", str(path), "--verify"],
                          capture_output=True, text=True)
    assert proc.returncode == 1
    assert "ChecksumError" in proc.stderr and "tile 19/" in proc.stderr


def test_inspect_missing_archive_is_a_clear_error(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "none.pmtiles")]) == 1
    assert "cannot open archive" in capsys.readouterr().err
