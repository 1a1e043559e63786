"""Robots by name: the built-in arms shipped with kincal, robot files (TOML) and URDFs.

:func:`load_robot` is how a name or a path becomes a :class:`~kincal.model.robot.Robot`; the
model layer below takes only Robot objects, so the names are resolved here, at the edges.
"""

from __future__ import annotations

from pathlib import Path

from kincal.formats.builtin import BUILTIN_DIR, builtin_robot_names
from kincal.formats.robot_file import read_robot_file
from kincal.formats.urdf import read_urdf
from kincal.model.robot import Robot, RobotError


def load_robot(robot) -> Robot:
    """Return a :class:`Robot` from a built-in name, a robot file, or a Robot.

    Parameters
    ----------
    robot : str, os.PathLike or Robot
        A built-in name such as ``"rs10n"`` (:func:`builtin_robot_names`; it wins over a file or
        folder of the same name: write ``./rs10n`` for the file), or the path of a robot file (TOML,
        :mod:`kincal.formats.robot_file`) or of a URDF of a serial arm (``.urdf``, :func:`read_urdf`).

    Raises
    ------
    RobotError
        If the name is unknown and no such file exists, or the file is malformed.
    """
    if isinstance(robot, Robot):
        return robot
    text = str(robot)
    path = Path(text)
    builtin = BUILTIN_DIR / f"{text.lower()}.toml"
    bare = not (path.suffix or "/" in text or "\\" in text)
    if bare and builtin.exists():  # a built-in name wins over a file or folder of that name: ./ur5 is the file
        return read_robot_file(builtin)
    if path.exists():
        return read_urdf(path) if path.suffix.lower() == ".urdf" else read_robot_file(path)
    if not bare:
        raise RobotError(f"robot file {text!r} does not exist")
    raise RobotError(
        f"unknown robot {text!r}: not a built-in name ({', '.join(builtin_robot_names())}) "
        "and not an existing robot file"
    )


def rs10n() -> Robot:
    """The Kawasaki RS10N exactly as in the memoir's Table 2 (modified DH)."""
    return load_robot("rs10n")


def ur10() -> Robot:
    """The Universal Robots UR10 (CB3), the manufacturer's standard-DH table (see its ``source``).

    Its probe point is that of the shipped real-arm dataset (``data/real/ur10-landgraf2021``).
    """
    return load_robot("ur10")
