"""Chapter 1 exercises, their reference solutions and checkers: DH link transforms, Jacobian columns.

The checkers compare with :func:`kincal.model.transforms.link_transform` and
:func:`kincal.model.kinematics.identification_jacobian`, independent of the matrices a student writes out.
"""

from __future__ import annotations

import numpy as np

from kincal.exercises.checking import Case, CheckResult, Mistake, check, random_configurations
from kincal.exercises.registry import exercise
from kincal.model.kinematics import identification_jacobian, joint_frames, smr_positions
from kincal.formats.robots import rs10n
from kincal.model.transforms import link_transform, rot, trans

__all__ = ["check_craig_link_transform", "check_jacobian_columns", "check_standard_dh_transform",
           "craig_link_transform", "jacobian_columns", "standard_dh_transform"]


# --------------------------------------------------------------- reference solutions


def craig_link_transform(alpha, a, theta, d):
    """Modified (Craig) DH link transform (III.1): RotX(α) TransX(a) RotZ(θ) TransZ(d).

    Parameters
    ----------
    alpha : float
        Link twist α_{i-1} [rad].
    a : float
        Link length a_{i-1} [mm].
    theta : float
        Joint angle θ_i [rad].
    d : float
        Link offset d_i [mm].

    Returns
    -------
    T : ndarray, shape (4, 4)
        Transform from frame i-1 to frame i [mm].
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def standard_dh_transform(theta, d, a, alpha):
    """Standard (distal) DH link transform (I.3)/(I.4): RotZ(θ) TransZ(d) TransX(a) RotX(α).

    Parameters
    ----------
    theta : float
        Joint angle θ_i [rad].
    d : float
        Link offset d_i [mm].
    a : float
        Link length a_i [mm].
    alpha : float
        Link twist α_i [rad].

    Returns
    -------
    T : ndarray, shape (4, 4)
        Transform from frame i-1 to frame i [mm].
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def jacobian_columns(frames, p, i):
    """Columns Δθ_i and Δd_i of the identification Jacobian (III.7), modified DH.

    Parameters
    ----------
    frames : ndarray, shape (M, n + 1, 4, 4)
        World-to-frame transforms of every DH frame at M poses
        (:func:`kincal.model.kinematics.joint_frames`); ``frames[:, k]`` is frame k.
    p : ndarray, shape (M, 3)
        SMR positions at the same poses [mm].
    i : int
        Joint number, 1 … n.

    Returns
    -------
    dp_dtheta : ndarray, shape (M, 3)
        ∂p/∂θ_i [mm/rad].
    dp_dd : ndarray, shape (M, 3)
        ∂p/∂d_i [mm/mm].
    """
    z = frames[:, i, :3, 2]  # axis z_i of frame i, (M, 3)
    o = frames[:, i, :3, 3]  # origin of frame i, (M, 3)
    return np.cross(z, p - o), z.copy()


# --------------------------------------------------------------- checkers

_TRANSFORM_HINTS = {
    "shape": "A homogeneous transform (I.1) is 4x4: the 3x3 rotation, the translation column, "
             "and the bottom row [0, 0, 0, 1].",
}


def _link_cases(seed: int, order) -> list[Case]:
    """Hand-picked and random link parameters; ``order`` maps (alpha, a, theta, d) to the argument tuple."""
    rng = np.random.default_rng(seed)
    robot = rs10n()
    cases = [Case(order(*link), label=label) for link, label in (
        ((0.0, 0.0, 0.0, 0.0), "all zero: the identity"), ((0.0, 0.0, 0.0, 100.0), "pure offset d = 100 mm"),
        ((0.0, 0.0, 0.5, 0.0), "pure joint rotation θ = 0.5 rad"), ((-np.pi / 2, 0.0, 0.0, 0.0), "pure twist α = −π/2"),
        ((0.0, 100.0, 0.0, 0.0), "pure length a = 100 mm"))]
    for k, (alpha, a, d, _offset) in enumerate(robot.dh):
        theta = float(rng.uniform(-np.pi, np.pi))
        cases.append(Case(order(float(alpha), float(a), theta, float(d)), label=f"RS10N link {k + 1}, random θ"))
    for k in range(4):
        alpha, theta = rng.uniform(-np.pi, np.pi, size=2)
        a, d = rng.uniform(-800.0, 800.0, size=2)
        cases.append(Case(order(float(alpha), float(a), float(theta), float(d)), label=f"random link {k + 1}, seed {seed}"))
    return cases


def _craig_reference(alpha, a, theta, d):
    return link_transform("modified", alpha, a, d, theta)


def _standard_reference(theta, d, a, alpha):
    return link_transform("standard", alpha, a, d, theta)


@exercise("ex-dh-craig-link", 1, "craig_link_transform", "The Craig link transform (III.1)")
def check_craig_link_transform(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``craig_link_transform(alpha, a, theta, d) -> (4, 4)`` against RotX(α) TransX(a) RotZ(θ) TransZ(d).

    Parameters
    ----------
    student_function : callable
    seed : int
        Seed of the random link parameters.
    """
    mistakes = [
        Mistake(lambda alpha, a, theta, d: link_transform("standard", alpha, a, d, theta),
                "You wrote the standard (distal) DH transform of (I.3)/(I.4), RotZ(θ) TransZ(d) TransX(a) RotX(α). "
                "Craig's modified transform (III.1), the one of Table 2, applies the x-axis motions first: "
                "RotX(α_{i-1}) TransX(a_{i-1}) RotZ(θ_i) TransZ(d_i)."),
        Mistake(lambda alpha, a, theta, d: trans(0, 0, d) @ rot("z", theta) @ trans(a, 0, 0) @ rot("x", alpha),
                "You multiplied the four elementary transforms in reverse order. The product "
                "RotX(α) TransX(a) RotZ(θ) TransZ(d) is read left to right, each motion about the axes of the frame "
                "the previous ones produced."),
        Mistake(lambda alpha, a, theta, d: _craig_reference(-alpha, a, -theta, d),
                "Your rotations turn the wrong way: the sine terms have the wrong sign. "
                "Rot(z, θ) has −sin θ in row 1, column 2 (row 0, column 1 in numpy)."),
        Mistake(lambda alpha, a, theta, d: _craig_reference(theta, a, alpha, d),
                "You swapped α and θ: α (the twist) turns about x, θ (the joint angle) about z."),
        Mistake(lambda alpha, a, theta, d: _craig_reference(np.deg2rad(alpha), a, np.deg2rad(theta), d),
                "You converted the angles from degrees to radians, but they are already in radians "
                "(everything in kincal is in mm and rad)."),
    ]
    cases = _link_cases(seed, lambda alpha, a, theta, d: (alpha, a, theta, d))
    return check(student_function, _craig_reference, cases, rtol=1e-9, atol=1e-9,
                 name="craig_link_transform", mistakes=mistakes, hints=_TRANSFORM_HINTS)


def _memoir_misprint(theta, d, a, alpha):
    """(I.4) as printed: α_i where a_i belongs in the translation column."""
    T = _standard_reference(theta, d, a, alpha)
    T[0, 3] = alpha * np.cos(theta)
    T[1, 3] = alpha * np.sin(theta)
    return T


@exercise("ex-dh-standard-link", 1, "standard_dh_transform", "The standard DH link transform (I.4)")
def check_standard_dh_transform(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``standard_dh_transform(theta, d, a, alpha) -> (4, 4)`` against RotZ(θ) TransZ(d) TransX(a) RotX(α)."""
    mistakes = [
        Mistake(_memoir_misprint,
                "You copied the misprint of the memoir's (I.4): its translation column reads α_i cos θ_i, "
                "α_i sin θ_i, but the product (I.3) gives a_i cos θ_i, a_i sin θ_i — a length, not an angle."),
        Mistake(lambda theta, d, a, alpha: link_transform("modified", alpha, a, d, theta),
                "You wrote Craig's modified transform (III.1). The standard convention (I.3) moves along z first: "
                "RotZ(θ_i) TransZ(d_i) TransX(a_i) RotX(α_i)."),
        Mistake(lambda theta, d, a, alpha: rot("x", alpha) @ trans(a, 0, 0) @ trans(0, 0, d) @ rot("z", theta),
                "You multiplied the four elementary transforms of (I.3) in reverse order."),
        Mistake(lambda theta, d, a, alpha: _standard_reference(-theta, d, a, -alpha),
                "Your rotations turn the wrong way: the sine terms have the wrong sign."),
        Mistake(lambda theta, d, a, alpha: _standard_reference(np.deg2rad(theta), d, a, np.deg2rad(alpha)),
                "You converted the angles from degrees to radians, but they are already in radians."),
    ]
    cases = _link_cases(seed, lambda alpha, a, theta, d: (theta, d, a, alpha))
    return check(student_function, _standard_reference, cases, rtol=1e-9, atol=1e-9,
                 name="standard_dh_transform", mistakes=mistakes, hints=_TRANSFORM_HINTS)


def _jacobian_cases(seed: int, n_poses: int = 5) -> list[Case]:
    """RS10N at random poses and small random deviations; expected columns from the package."""
    rng = np.random.default_rng(seed)
    robot = rs10n()
    n = robot.n_joints
    cases = []
    for i in range(1, n + 1):
        q = random_configurations(robot, rng, n_poses)
        deviations = np.concatenate([rng.normal(0.0, 0.01, n), rng.normal(0.0, 1.0, 2 * n), rng.normal(0.0, 0.01, n)])
        frames = joint_frames(robot, q, deviations)
        p = smr_positions(robot, q, deviations)
        jac = identification_jacobian(robot, q, deviations)
        expected = (jac[:, :, 3 * n + i - 1], jac[:, :, 2 * n + i - 1])
        cases.append(Case((frames, p, i), label=f"RS10N, {n_poses} random poses, joint {i}", expected=expected))
    return cases


@exercise("ex-dh-jacobian-column", 1, "jacobian_columns", "Two columns of the identification Jacobian (III.7)")
def check_jacobian_columns(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``jacobian_columns(frames, p, i) -> (dp_dtheta (M, 3), dp_dd (M, 3))`` against (III.7)."""

    def columns(frames, p, k, axis=2, lever=True):  # (u × (p − o), u) for the axis u and origin o of frame k
        u, o = frames[:, k, :3, axis], frames[:, k, :3, 3]
        return np.cross(u, p - o if lever else p), u

    mistakes = [
        Mistake(lambda frames, p, i: columns(frames, p, i - 1),
                "You used the axis z_{i-1} and origin of frame i-1: that is the standard-DH column. In the modified "
                "convention (III.1), θ_i and d_i act about and along z_i, the z axis of frame i = frames[:, i]."),
        Mistake(lambda frames, p, i: columns(frames, p, i, lever=False),
                "∂p/∂θ_i is z_i × (p − o_i): the lever arm runs from the origin o_i of frame i to the SMR, "
                "not from the world origin."),
        Mistake(lambda frames, p, i: columns(frames, p, i - 1, axis=0),
                "You used the x axis of frame i-1: those are the Δα_{i-1} and Δa_{i-1} columns. Δθ_i and Δd_i "
                "act about and along z_i."),
        Mistake(lambda frames, p, i: columns(frames, p, i)[::-1], "Your two outputs are swapped: return (dp_dtheta, dp_dd) in that order."),
    ]
    hints = {"shape": "Both outputs are (M, 3): one row per pose, the x, y, z components of ∂p in the world frame. "
                      "frames[:, i, :3, 2] is the (M, 3) array of the z_i axes."}
    return check(student_function, None, _jacobian_cases(seed), rtol=1e-9, atol=1e-9,
                 name="jacobian_columns", mistakes=mistakes, hints=hints, output_names=("dp_dtheta", "dp_dd"),
                 parameter_names=("frames", "p", "i"))
