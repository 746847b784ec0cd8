"""``tools/chunk_bytes.py``: a file's bytes split by chunk type, framing included, sum to its size."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools import chunk_bytes, make_vectors, shared_recordings


@pytest.mark.parametrize("name", ["pca-segments", "identity-runs", "copies"])
def test_the_chunks_and_the_signature_make_the_whole_file(name):
    data = (make_vectors.OUT / f"{name}.bst").read_bytes()
    parts = chunk_bytes.chunk_bytes(data)
    assert sum(parts.values()) == len(data)
    assert {"HEAD", "LABL", "MODL", "MASK", "SHAP", "BEND", chunk_bytes.SIGNATURE} <= set(parts)


@pytest.mark.skipif(not Path(shared_recordings.SHARED).is_dir(), reason="../shared is absent")
def test_the_table_lists_every_chunk_of_one_recording(capsys):
    assert chunk_bytes.main(["--recordings", "optotrak"]) == 0
    out = capsys.readouterr().out
    assert "3 files (1 recordings x 3 targets)" in out and "| SHAP |" in out and "| all |" in out
