"""The committed type stubs match the built module (regenerated here)."""
import pathlib
import shutil
import subprocess
import sys

import pytest

STUB = pathlib.Path(__file__).resolve().parents[2] / "bindings" / "python" / "ironcal" / "_ironcal.pyi"


@pytest.mark.skipif(shutil.which("pybind11-stubgen") is None, reason="pybind11-stubgen not installed")
def test_stubs_are_current(tmp_path):
    subprocess.run(["pybind11-stubgen", "ironcal._ironcal", "-o", str(tmp_path), "--ignore-invalid-expressions", ".*"],
                   check=True, capture_output=True)
    fresh = (tmp_path / "ironcal" / "_ironcal.pyi").read_text()
    assert fresh == STUB.read_text(), (
        "bindings changed: regenerate with `pybind11-stubgen ironcal._ironcal -o bindings/python "
        "--ignore-invalid-expressions '.*'`")
