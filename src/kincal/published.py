"""The memoir's published tables, shipped inside the package.

The files live in ``kincal/data/memoir/`` (provenance in its ``README.md``) and
are read through :mod:`importlib.resources`, so they are found the same way
from a source checkout, an editable install or a built wheel.

Table 2 holds the RS10N's nominal modified-DH parameters; Table 3 the
deviations the memoir identified, with the EKF and EKF+PF columns.  Table 3
row ``i`` holds Δα_{i-1}, Δa_{i-1}, Δd_i, Δθ_i (rad, mm, mm, rad).
"""

from __future__ import annotations

import csv
import io
from importlib import resources


__all__ = ["memoir_file", "table3_deviations", "table3_rows", "table3"]

#: Column prefixes of Table 3's two methods.
TABLE3_METHODS = ("ekf", "ekf_pf")


def memoir_file(name: str):
    """A published file (``"table2.csv"``, ``"table3.csv"``) as an :class:`importlib.resources` traversable."""
    path = resources.files("kincal") / "data" / "memoir" / name
    if not path.is_file():
        raise FileNotFoundError(f"kincal's published data file {name!r} is missing from the installed package")
    return path


def table3_rows(method: str = "ekf_pf") -> tuple[tuple[float, float, float, float], ...]:
    """One method's column of Table 3, row i = (Δα_{i-1} rad, Δa_{i-1} mm, Δd_i mm, Δθ_i rad).

    Parameters
    ----------
    method : {"ekf", "ekf_pf"}
    """
    if method not in TABLE3_METHODS:
        raise ValueError(f"Table 3 has the methods {TABLE3_METHODS}, not {method!r}")
    text = memoir_file("table3.csv").read_text(encoding="utf-8")
    keys = [f"{method}_{q}" for q in ("dalpha_rad", "da_mm", "dd_mm", "dtheta_rad")]
    return tuple(tuple(float(row[k]) for k in keys) for row in csv.DictReader(io.StringIO(text)))


def table3_deviations(method: str = "ekf_pf") -> dict[str, float]:
    """One method's column of Table 3 by parameter name: ``alpha0``–``alpha5``, ``a0``–``a5``
    [rad, mm], ``d1``–``d6`` [mm], ``theta1``–``theta6`` [rad] (the names of
    :attr:`kincal.model.robot.Robot.parameter_names` for the RS10N).

    Parameters
    ----------
    method : {"ekf", "ekf_pf"}

    Examples
    --------
    >>> from kincal.formats.robots import rs10n
    >>> rs10n().deviations_from_dict(table3_deviations("ekf")).shape
    (24,)
    """
    values = {}
    for i, (dalpha, da, dd, dtheta) in enumerate(table3_rows(method), start=1):
        values.update({f"alpha{i - 1}": dalpha, f"a{i - 1}": da, f"d{i}": dd, f"theta{i}": dtheta})
    return values


def table3():
    """Table 3 as published, a :class:`pandas.DataFrame` indexed by joint (1–6)."""
    import pandas as pd  # here, not at the top: the simulation (``kincal simulate``) reads Table 3 without pandas

    with memoir_file("table3.csv").open("r", encoding="utf-8") as handle:
        return pd.read_csv(handle, index_col="joint")
