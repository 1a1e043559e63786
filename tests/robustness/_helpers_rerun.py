"""Helpers of the output-policy, interruption and notebook-parameter robustness tests."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def kincal(*args, cwd, timeout=300, env=None):
    """Run ``python -m kincal ARGS`` in ``cwd``; return the CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "kincal", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=env)


def tree_hash(*roots) -> dict:
    """``{path: sha256}`` of every file under ``roots`` (files or folders), and every folder name."""
    found = {}
    for root in map(Path, roots):
        paths = [root] if root.is_file() else sorted(root.rglob("*"))
        for path in paths:
            if "__pycache__" in path.parts or ".pytest_cache" in path.parts:
                continue
            found[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "dir"
    return found


def listing(folder) -> list[str]:
    """Names in ``folder``, hidden ones included, but the marker of a folder kincal wrote (``.kincal-output.json``)."""
    return sorted(name for name in os.listdir(folder) if name != ".kincal-output.json")


def assert_clean_error(proc, code: int, *culprits: str) -> None:
    """Exit code ``code``, one ``kincal ...: error:`` message naming every culprit, no traceback."""
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    assert "error:" in proc.stderr, proc.stderr
    for culprit in culprits:
        assert culprit in proc.stderr, (culprit, proc.stderr)
