"""Which parameters a calibration identifies: the parameter groups and the identifiable set.

:func:`parse_groups` reads ``--identify base,tool,dh``; :func:`select_parameters` picks an
identifiable set by QR with column pivoting of the column-scaled stacked Jacobian (III.7), group by
group in a priority order (:func:`priority_tiers`), naming for each fixed parameter the dependent
combination that moves no measured point.  Used by the own-arm workflow (:mod:`kincal.arm.stages`)
and campaign planning (:mod:`kincal.arm.planning`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kincal.analysis import identifiability
from kincal.model.error_model import GROUPS

__all__ = ["DEFAULT_PRIORITY", "GROUP_ALIASES", "FixedParameter", "ParameterSelection", "parse_groups",
           "priority_tiers", "candidate_selection", "select_parameters"]

#: Order in which groups claim the identifiable directions (first wins).
DEFAULT_PRIORITY = ("base", "smr", "dh")

#: Accepted spellings of the parameter groups (``--identify base,tool,dh``).
GROUP_ALIASES = {"dh": "dh", "smr": "smr", "tool": "smr", "base": "base", "compliance": "compliance"}

#: A fixed parameter's combination lists the selected parameters whose
#: column-scaled coefficient exceeds this fraction of the largest one.
_COMBINATION_THRESHOLD = 1e-3


def parse_groups(groups) -> tuple[str, ...]:
    """Normalise ``"base,tool,dh"`` or a sequence to model group names, order dh, smr, base.

    ``"tool"`` is an alias of ``"smr"``; ``"compliance"`` (gravity-induced
    joint deflection, :mod:`kincal.calibration.full_pose`) comes last.

    Raises
    ------
    ValueError
        Unknown or repeated group, or none.
    """
    items = [g.strip().lower() for g in groups.split(",")] if isinstance(groups, str) else [str(g).lower() for g in groups]
    items = [g for g in items if g]
    unknown = [g for g in items if g not in GROUP_ALIASES]
    if unknown or not items:
        raise ValueError(f"unknown parameter group(s) {unknown or items!r}; choose from dh, smr (alias tool), base, compliance")
    mapped = [GROUP_ALIASES[g] for g in items]
    if len(set(mapped)) != len(mapped):
        raise ValueError(f"parameter group repeated in {items!r} (tool is smr)")
    return tuple(g for g in GROUPS if g in mapped) + (("compliance",) if "compliance" in mapped else ())


def priority_tiers(model, priority=DEFAULT_PRIORITY) -> list[list[int]]:
    """Column indices of ``model``'s groups (a :class:`~kincal.model.error_model.CalibrationModel`) in
    priority order, the tiers of :func:`select_parameters` (unlisted groups last, in vector order)."""
    items = [priority] if isinstance(priority, str) else list(priority or ())
    if len(items) == 1 and "," in items[0]:
        items = items[0].split(",")
    named = []
    for item in items:
        key = str(item).strip().lower()
        if key not in GROUP_ALIASES:
            raise ValueError(f"unknown group {item!r} in priority; choose from dh, smr (alias tool), base")
        named.append(GROUP_ALIASES[key])
    order = [g for g in dict.fromkeys(named + list(GROUPS)) if g in model.groups]
    return [list(range(model.n_params)[model.slices[g]]) for g in order]


@dataclass(frozen=True)
class FixedParameter:
    """A parameter left at its nominal value, and why.

    Attributes
    ----------
    name : str
    kind : {"merged", "no effect", "excluded"}
        ``"merged"``: its Jacobian column is a combination of selected ones;
        ``"no effect"``: it moves no measured point at all; ``"excluded"``:
        not among the candidates (the user's mask).
    combination : str
        Direction ``name − Σ b_i partner_i`` (parameter units mm, rad) that
        moves no measured point, e.g. ``"theta1 - base_rz"``; empty otherwise.
    partners : tuple of str
        The selected parameters that absorb its deviation.
    residual : float
        Part of its scaled column outside the span of the selected columns
        (0 for an exact structural dependency; at most the rank tolerance).
    """

    name: str
    kind: str
    combination: str = ""
    partners: tuple = ()
    residual: float = 0.0

    @property
    def reason(self) -> str:
        """One sentence for the report."""
        if self.kind == "excluded":
            return "not identified (excluded from the candidates by the mask)"
        if self.kind == "no effect":
            return "moves no measured point at these poses; fixed at its nominal value"
        exact = "exactly" if self.residual < 1e-9 else f"up to {self.residual:.1e} (scaled)"
        return (f"merged into {', '.join(self.partners)}: {self.combination} moves no measured point "
                f"({exact}), so it is fixed at its nominal value and its deviation is absorbed by them")

    def as_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "combination": self.combination,
                "partners": list(self.partners), "residual": float(self.residual), "reason": self.reason}


@dataclass(frozen=True, eq=False)
class ParameterSelection:
    """Which parameters are identified (a basis of the identifiable subspace) and which are fixed.

    Attributes
    ----------
    names : tuple of str, length p
    selected : ndarray of bool, shape (p,)
    fixed : tuple of FixedParameter
        Every non-selected parameter, in vector order.
    rank : int
        SVD rank of the candidates' scaled Jacobian (:func:`kincal.analysis.identifiability.analyse`);
        equals ``selected.sum()`` unless a direction sits at the tolerance.
    pivots : dict
        ``{name: |R_kk|}`` of the selected parameters: the part of each scaled
        column not explained by the parameters selected before it (1 = new
        direction, small = weakly identifiable).
    rtol : float
    """

    names: tuple
    selected: np.ndarray
    fixed: tuple
    rank: int
    pivots: dict
    rtol: float

    @property
    def selected_names(self) -> tuple[str, ...]:
        return tuple(n for n, s in zip(self.names, self.selected) if s)

    @property
    def fixed_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fixed)

    def as_dict(self) -> dict:
        return {"selected": list(self.selected_names), "fixed": [f.as_dict() for f in self.fixed],
                "rank": int(self.rank), "n_selected": int(self.selected.sum()),
                "pivots": {k: float(v) for k, v in self.pivots.items()}, "rtol": float(self.rtol),
                "method": "QR with column pivoting of the column-scaled stacked Jacobian, group by group"}


def select_parameters(jacobian, names, *, candidates=None, tiers=None,
                      rtol: float = identifiability.DEFAULT_RTOL) -> ParameterSelection:
    """Choose a basis of the identifiable parameters by pivoted QR, tier by tier.

    Parameters
    ----------
    jacobian : array_like, shape (M, 3, p) or (3M, p)
        Identification Jacobian (III.7) at the start point [mm/rad, mm/mm].
    names : sequence of str, length p
    candidates : array_like of bool, shape (p,), optional
        Parameters that may be identified (default all).
    tiers : sequence of sequences of int, optional
        Column indices in priority order: the columns of tier 1 are selected
        first (pivoted QR among themselves), then those of tier 2 whose part
        orthogonal to the columns already selected is above the tolerance,
        and so on.  Default: one tier, all columns.
    rtol : float
        A column is selected while its residual ``|R_kk|`` exceeds
        ``rtol · s_max`` (s_max the largest singular value of the scaled
        candidates), the tolerance of :func:`kincal.analysis.identifiability.analyse`.

    Returns
    -------
    ParameterSelection
    """
    J = identifiability.stack(jacobian)
    names = tuple(names)
    p = J.shape[1]
    if len(names) != p:
        raise ValueError(f"{len(names)} names for a Jacobian with {p} columns")
    cand = np.ones(p, bool) if candidates is None else np.asarray(candidates, bool)
    scale, zero = identifiability.column_scale(J)
    Js = J * scale
    # the shape of the candidates: checked by pivoted_selection, before they are used here
    selected, residuals = identifiability.pivoted_selection(J, candidates=cand, tiers=tiers, scale=scale, rtol=rtol)
    pivots = {names[j]: r for j, r in zip(selected, residuals)}
    mask = np.zeros(p, bool)
    mask[selected] = True
    rank = identifiability.analyse(J[:, cand], [n for n, c in zip(names, cand) if c], rtol=rtol).rank if cand.any() else 0
    fixed = []
    S = np.flatnonzero(mask)
    for j in range(p):
        if mask[j]:
            continue
        if not cand[j]:
            fixed.append(FixedParameter(names[j], "excluded"))
            continue
        if zero[j] or S.size == 0:
            fixed.append(FixedParameter(names[j], "no effect"))
            continue
        c, *_ = np.linalg.lstsq(Js[:, S], Js[:, j], rcond=None)
        residual = float(np.linalg.norm(Js[:, j] - Js[:, S] @ c))
        keep = np.abs(c) > _COMBINATION_THRESHOLD * np.abs(c).max()
        b = c * scale[S] / scale[j]  # parameter units: x_j has the effect of b x_j on S
        direction = np.zeros(p)
        direction[j] = 1.0
        direction[S[keep]] = -b[keep]
        direction *= np.sign(direction[np.flatnonzero(direction)[0]])  # "d2 - d3", not "-d2 + d3"
        combination = identifiability.format_combination(direction, names, threshold=1e-15)
        fixed.append(FixedParameter(names[j], "merged", combination, tuple(names[i] for i in S[keep]), residual))
    return ParameterSelection(names=names, selected=mask, fixed=tuple(fixed), rank=int(rank),
                              pivots=pivots, rtol=float(rtol))


def candidate_selection(jacobian, names, candidates, rtol: float = identifiability.DEFAULT_RTOL) -> ParameterSelection:
    """Every candidate identified, no selection (the others ``excluded``), with the rank of their columns.

    Parameters
    ----------
    jacobian : array_like, shape (M, r, p) or (r M, p)
    names : sequence of str, length p
    candidates : ndarray of bool, shape (p,)
    rtol : float
        Rank tolerance (:func:`kincal.analysis.identifiability.analyse`).
    """
    names = tuple(names)
    J = identifiability.stack(jacobian)[:, candidates]
    rank = identifiability.analyse(J, [n for n, c in zip(names, candidates) if c], rtol=rtol).rank
    fixed = tuple(FixedParameter(n, "excluded") for n, c in zip(names, candidates) if not c)
    return ParameterSelection(names=names, selected=candidates.copy(), fixed=fixed, rank=rank, pivots={},
                              rtol=float(rtol))
