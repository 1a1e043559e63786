"""The robustness suite's scratch-folder fixture (imported by the test modules: a conftest.py here would shadow tests/conftest.py, which other test modules import by name)."""

import shutil
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "data" / "examples"


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A scratch folder holding a copy of the UR5 example, as the current directory."""
    shutil.copy(EXAMPLES / "ur5.toml", tmp_path / "ur5.toml")
    for name in ("identification.csv", "identification.meta.json", "validation.csv", "validation.meta.json"):
        shutil.copy(EXAMPLES / "ur5-tracker" / name, tmp_path / name)
    monkeypatch.chdir(tmp_path)
    return tmp_path
