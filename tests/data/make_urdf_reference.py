"""Write ``tests/data/urdf_yourdfpy.json``: yourdfpy's forward kinematics of kincal's URDF exports.

``tests/test_urdf.py`` checks kincal's URDF export and import against these values, computed once
with an independent URDF library (yourdfpy, which brings trimesh, lxml, networkx and a dozen
geometry packages: too much to install for one test).  For each case the file holds the URDF text
yourdfpy read, the joint values (kincal units: rad, mm for a prismatic joint) and what yourdfpy
gave for them (SMR or tool positions [mm], flange transforms with the translation in mm).  The test
checks that kincal still writes the same URDF (same elements, same numbers) and still computes the
same positions, so a change to the export or to the kinematics fails until this script is re-run.

Re-run from the repository root after a deliberate change to the URDF export (``pip install
yourdfpy`` first; it is not in any extra)::

    PYTHONPATH=src:tests python tests/data/make_urdf_reference.py
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np
import yourdfpy

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import test_urdf as cases  # noqa: E402  (the robots and configurations the tests use)

from kincal.formats.urdf import robot_to_urdf  # noqa: E402

OUT = Path(__file__).with_name("urdf_yourdfpy.json")


def _model(text: str) -> yourdfpy.URDF:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "arm.urdf"
        path.write_text(text)
        return yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)


def _short(q):
    """Joint values rounded to 1e-6 (before yourdfpy sees them): a shorter file, the same test."""
    return np.round(q, 6)


def _transforms(model, names, q, to_urdf, frame, base):
    out = np.empty((q.shape[0], 4, 4))
    for k in range(q.shape[0]):
        model.update_cfg(dict(zip(names, q[k] * to_urdf)))
        out[k] = model.get_transform(frame, base)
        out[k, :3, 3] *= 1000.0  # m -> mm
    return out


def arm_case(robot, smr_seed, smr_m, flange_seed=None, flange_m=0):
    text = robot_to_urdf(robot)
    model = _model(text)
    names = [f"joint{i + 1}" for i in range(robot.n_joints)]
    assert list(model.actuated_joint_names) == names
    to_urdf = np.array([1.0 if t == "R" else 1e-3 for t in robot.joint_types])  # prismatic: mm -> m
    q = _short(cases._configurations(robot, np.random.default_rng(smr_seed), m=smr_m))
    case = {"urdf": text, "q": q.tolist(),
            "smr_mm": _transforms(model, names, q, to_urdf, "smr", "world")[:, :3, 3].tolist()}
    if flange_m:
        qf = _short(cases._configurations(robot, np.random.default_rng(flange_seed), m=flange_m))
        case["flange_q"] = qf.tolist()
        case["flange"] = _transforms(model, names, qf, to_urdf, "flange", "world").tolist()
    return case


def main() -> None:
    reference = {
        "provenance": {
            "library": "yourdfpy",
            "version": importlib.metadata.version("yourdfpy"),
            "date": datetime.date.today().isoformat(),
            "script": "tests/data/make_urdf_reference.py",
            "python": platform.python_version(),
            "numpy": np.__version__,
            "note": "joint values in kincal units (rad; mm for prismatic joints), positions in mm",
        },
        "arms": {name: arm_case(robot, 11, 1000, 5, 20) for name, robot in cases.robots().items()},
    }
    reference["arms"]["rpr"] = arm_case(cases.rpr(), 8, 200)
    model = _model(cases.VENDOR_URDF)
    q = _short(np.random.default_rng(4).uniform(-2, 2, size=(500, 4)))
    tool = _transforms(model, ["j1", "j2", "j3", "j4"], q, np.ones(4), "tool0", "base_link")
    reference["vendor"] = {"urdf": cases.VENDOR_URDF, "q": q.tolist(), "tool0_mm": tool[:, :3, 3].tolist()}
    OUT.write_text(json.dumps(reference, separators=(",", ":")) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
