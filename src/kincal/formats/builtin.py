"""The robot files shipped with kincal (``kincal/robots/*.toml``): their folder and names.

Apart from :mod:`kincal.formats.robots`, which reads them, so that the command line can list
the names in its help without loading numpy and scipy.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["BUILTIN_DIR", "builtin_robot_names"]

#: The folder of the shipped robot files.
BUILTIN_DIR = Path(__file__).resolve().parents[1] / "robots"


def builtin_robot_names() -> list[str]:
    """Names of the robots shipped with kincal (``kincal fk NAME``)."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))
