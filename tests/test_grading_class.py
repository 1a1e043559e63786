"""A class as a teacher receives it, graded by ``kincal exercises grade --jobs 2``.

Independent correct answers (written from the statements, not from
the reference solutions of ``kincal.exercises``), the false-pass and false-fail routes of issue
27, the usual mistakes and misbehaving notebooks, and folder entries that are
not notebooks.  Each row of the grade sheet has its expected verdict here; the
whole class is graded once (a session-scoped fixture) and every verdict is
compared.
"""

from __future__ import annotations

import csv
import json
import os
import textwrap
from pathlib import Path

import pytest

from kincal.cli import main

TIME_LIMIT = 15


def _edit(source: str, old: str, new: str) -> str:
    """``source`` with ``old`` replaced by ``new``; ``old`` must occur (a route that silently stays correct is no route)."""
    assert old in source, old
    return source.replace(old, new)

# --------------------------------------------------------------------------- correct answers, from the statements

IMPORTS = "import math\nimport numpy as np\nimport scipy.linalg\n"

CORRECT = {
    "craig_link_transform": [
        """
        def craig_link_transform(alpha, a, theta, d):
            ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
            return np.array([[ct, -st, 0.0, a],
                             [st * ca, ct * ca, -sa, -sa * d],
                             [st * sa, ct * sa, ca, ca * d],
                             [0.0, 0.0, 0.0, 1.0]])
        """,
        """
        def _rx(t):
            m = np.eye(4); m[1, 1] = m[2, 2] = np.cos(t); m[2, 1] = np.sin(t); m[1, 2] = -np.sin(t); return m
        def _rz(t):
            m = np.eye(4); m[0, 0] = m[1, 1] = np.cos(t); m[1, 0] = np.sin(t); m[0, 1] = -np.sin(t); return m
        def _tr(x, y, z):
            m = np.eye(4); m[:3, 3] = (x, y, z); return m
        def craig_link_transform(alpha, a, theta, d):
            return _rx(alpha) @ _tr(a, 0, 0) @ _rz(theta) @ _tr(0, 0, d)
        """,
        # a computed top-level constant, as Jupyter and `check` accept it
        """
        EYE4 = np.eye(4)
        def craig_link_transform(alpha, a, theta, d):
            T = EYE4.copy()
            c, s = math.cos(alpha), math.sin(alpha)
            R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ np.array(
                [[math.cos(theta), -math.sin(theta), 0], [math.sin(theta), math.cos(theta), 0], [0, 0, 1]])
            T[:3, :3] = R
            T[:3, 3] = np.array([a, 0.0, 0.0]) + np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ np.array([0, 0, d])
            return T
        """,
        # the library's elementary transforms, imported when the function runs
        """
        def craig_link_transform(alpha, a, theta, d):
            from kincal.model.transforms import rot, trans
            return rot("x", alpha) @ trans(a, 0, 0) @ rot("z", theta) @ trans(0, 0, d)
        """,
    ],
    "standard_dh_transform": [
        """
        def standard_dh_transform(theta, d, a, alpha):
            ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
            return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                             [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])
        """,
        """
        def standard_dh_transform(theta, d, a, alpha):
            def rz(t):
                return np.array([[np.cos(t), -np.sin(t), 0, 0], [np.sin(t), np.cos(t), 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
            def rx(t):
                return np.array([[1, 0, 0, 0], [0, np.cos(t), -np.sin(t), 0], [0, np.sin(t), np.cos(t), 0], [0, 0, 0, 1]])
            def tr(x, z):
                m = np.eye(4); m[0, 3] = x; m[2, 3] = z; return m
            return rz(theta) @ tr(0, d) @ tr(a, 0) @ rx(alpha)
        """,
    ],
    "jacobian_columns": [
        """
        def jacobian_columns(frames, p, i):
            z = frames[:, i, :3, 2]
            origin = frames[:, i, :3, 3]
            return np.cross(z, p - origin), z.copy()
        """,
        """
        def jacobian_columns(frames, p, i):
            out_t, out_d = np.empty_like(p), np.empty_like(p)
            for k in range(len(p)):
                axis = frames[k, i][:3, :3] @ np.array([0.0, 0.0, 1.0])
                r = p[k] - frames[k, i][:3, 3]
                out_t[k] = [axis[1] * r[2] - axis[2] * r[1], axis[2] * r[0] - axis[0] * r[2],
                            axis[0] * r[1] - axis[1] * r[0]]
                out_d[k] = axis
            return out_t, out_d
        """,
    ],
    "kalman_gain": [
        """
        def kalman_gain(P, H, R):
            S = H @ P @ H.T + R
            return np.linalg.solve(S, H @ P).T
        """,
        """
        def kalman_gain(P, H, R):
            S = H @ P @ H.T + R
            return scipy.linalg.cho_solve(scipy.linalg.cho_factor(S), H @ P.T).T
        """,
        """
        from scipy.linalg import solve as lin_solve
        def kalman_gain(P, H, R):
            PHt = P @ H.T
            return lin_solve(H @ PHt + R, PHt.T, assume_a="pos").T
        """,
    ],
    "joseph_update": [
        """
        def joseph_update(P, K, H, R):
            A = np.eye(P.shape[0]) - K @ H
            Q = A @ P @ A.T + K @ R @ K.T
            return (Q + Q.T) / 2
        """,
        """
        def joseph_update(P, K, H, R):
            n = len(P)
            A = np.identity(n) - np.dot(K, H)
            out = np.dot(np.dot(A, P), A.T) + np.dot(np.dot(K, R), K.T)
            return 0.5 * (out + out.T)
        """,
    ],
    "ekf_update": [
        """
        def ekf_update(x, P, z, hx, H, R):
            S = H @ P @ H.T + R
            K = np.linalg.solve(S, H @ P).T
            A = np.eye(len(x)) - K @ H
            Pn = A @ P @ A.T + K @ R @ K.T
            return x + K @ (z - hx), (Pn + Pn.T) / 2
        """,
        """
        def _gain(P, H, R):
            c = scipy.linalg.cho_factor(H @ P @ H.T + R)
            return scipy.linalg.cho_solve(c, H @ P).T
        def ekf_update(x, P, z, hx, H, R):
            K = _gain(P, H, R)
            IKH = np.eye(P.shape[0]) - K @ H
            Pn = IKH @ P @ IKH.T + K @ R @ K.T
            return x + K @ (z - hx), 0.5 * (Pn + Pn.T)
        """,
    ],
    "ukf_weights": [
        """
        def ukf_weights(L, alpha, beta, kappa):
            lam = alpha ** 2 * (L + kappa) - L
            Wm = np.full(2 * L + 1, 1.0 / (2.0 * (L + lam)))
            Wm[0] = lam / (L + lam)
            Wc = Wm.copy()
            Wc[0] += 1.0 - alpha ** 2 + beta
            return Wm, Wc
        """,
        """
        def ukf_weights(L, alpha, beta, kappa):
            lam = alpha * alpha * (L + kappa) - L
            rest = [0.5 / (L + lam)] * (2 * L)
            Wm = np.array([lam / (L + lam)] + rest)
            Wc = np.array([lam / (L + lam) + (1 - alpha * alpha + beta)] + rest)
            return Wm, Wc
        """,
    ],
    "systematic_resample": [
        """
        def systematic_resample(weights, u):
            N = len(weights)
            c = np.cumsum(weights)
            idx = np.searchsorted(c, (np.arange(N) + u) / N, side="right")
            return np.minimum(idx, N - 1)
        """,
        """
        def systematic_resample(weights, u):
            N = len(weights)
            out = np.empty(N, dtype=int)
            total, i = weights[0], 0
            for k in range(N):
                pos = (k + u) / N
                while pos >= total and i < N - 1:
                    i += 1
                    total += weights[i]
                out[k] = i
            return out
        """,
    ],
    "ess_from_log_weights": [
        """
        def ess_from_log_weights(log_weights):
            w = np.exp(log_weights - np.max(log_weights))
            return float(w.sum() ** 2 / np.sum(w * w))
        """,
        """
        from scipy.special import logsumexp
        def ess_from_log_weights(log_weights):
            return float(np.exp(2 * logsumexp(log_weights) - logsumexp(2 * log_weights)))
        """,
    ],
    "delta_e_statistics": [
        """
        def delta_e_statistics(predicted, measured):
            e = np.linalg.norm(predicted - measured, axis=1)
            return {"mean": e.mean(), "rms": np.sqrt(np.mean(e ** 2)), "max": e.max(), "std": e.std()}
        """,
        """
        def delta_e_statistics(predicted, measured):
            e = np.sqrt(((measured - predicted) ** 2).sum(axis=-1))
            m = float(np.mean(e))
            return dict(mean=m, rms=float(math.sqrt(np.mean(e * e))), max=float(np.max(e)),
                        std=float(math.sqrt(np.mean((e - m) ** 2))))
        """,
    ],
    "noise_floor_ratio": [
        """
        def noise_floor_ratio(observed_rms, J_ident, J_valid, R):
            p = J_ident.shape[-1]
            F = sum(Jk.T @ np.linalg.solve(R, Jk) for Jk in J_ident)
            C = scipy.linalg.cho_solve(scipy.linalg.cho_factor(F), np.identity(p))
            floor = math.sqrt(sum(np.trace(Jv @ C @ Jv.T) for Jv in J_valid) / len(J_valid))
            return observed_rms / floor
        """,
    ],
    "null_direction": [
        """
        def null_direction(J):
            A = J.reshape(-1, J.shape[-1])
            return np.linalg.svd(A)[2][-1]
        """,
        """
        def null_direction(J):
            x = scipy.linalg.null_space(J.reshape(-1, J.shape[-1]), rcond=1e-9)[:, 0]
            return x / np.linalg.norm(x)
        """,
    ],
    "sign_test": [
        """
        def sign_test(a, b):
            n_lower = int(np.sum(a < b))
            n = int(np.sum(a != b))
            p = sum(math.comb(n, k) for k in range(n_lower, n + 1)) / 2 ** n if n else 1.0
            return n_lower, n, p
        """,
        """
        from scipy.stats import binom
        def sign_test(a, b):
            lower, decided = int((a < b).sum()), int((a != b).sum())
            return lower, decided, (float(binom.sf(lower - 1, decided, 0.5)) if decided else 1.0)
        """,
        # a computed top-level constant from math
        """
        LOG_HALF = math.log(0.5)
        def sign_test(a, b):
            k, n = int(np.count_nonzero(a < b)), int(np.count_nonzero(a != b))
            if n == 0:
                return k, n, 1.0
            return k, n, math.fsum(math.comb(n, j) for j in range(k, n + 1)) * math.exp(n * LOG_HALF)
        """,
    ],
    "bootstrap_ratio_interval": [
        """
        def bootstrap_ratio_interval(a, b, n_boot, seed):
            v = np.log(a / b)
            idx = np.random.default_rng(seed).integers(0, v.size, size=(n_boot, v.size))
            low, high = np.quantile(np.median(v[idx], axis=1), [0.025, 0.975])
            return float(np.exp(low)), float(np.exp(high))
        """,
        """
        def bootstrap_ratio_interval(a, b, n_boot, seed):
            rng = np.random.default_rng(seed)
            n = len(a)
            draws = rng.integers(0, n, size=(n_boot, n))
            logs = np.log(a) - np.log(b)
            meds = np.median(logs[draws], axis=-1)
            return tuple(float(v) for v in np.exp(np.percentile(meds, [2.5, 97.5])))
        """,
    ],
    "register_base": [
        """
        def register_base(base_points, tracker_points):
            cb, ct = base_points.mean(axis=0), tracker_points.mean(axis=0)
            H = (base_points - cb).T @ (tracker_points - ct)
            U, _, Vt = np.linalg.svd(H)
            D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
            R = Vt.T @ D @ U.T
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = ct - R @ cb
            return T
        """,
        """
        from scipy.spatial.transform import Rotation
        def register_base(base_points, tracker_points):
            cb, ct = np.mean(base_points, axis=0), np.mean(tracker_points, axis=0)
            rotation, _ = Rotation.align_vectors(tracker_points - ct, base_points - cb)
            R = rotation.as_matrix()
            return np.block([[R, (ct - R @ cb)[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
        """,
    ],
    "calibration_alarms": [
        """
        def calibration_alarms(delta_e_before, delta_e_after, delta_e_identification, floor_rms):
            rms = lambda e: np.sqrt(np.mean(np.square(e)))
            after = rms(delta_e_after)
            return {"worse": bool(after > rms(delta_e_before)), "above_floor": bool(after > 2 * floor_rms),
                    "overfit": bool(after > 1.5 * rms(delta_e_identification)),
                    "outliers": bool(np.max(delta_e_after) > 4 * after)}
        """,
        """
        def calibration_alarms(delta_e_before, delta_e_after, delta_e_identification, floor_rms):
            def rms(e):
                return math.sqrt(float(np.mean(np.asarray(e, dtype=float) ** 2)))
            r = rms(delta_e_after)
            return dict(worse=r > rms(delta_e_before), above_floor=r > 2.0 * floor_rms,
                        overfit=r > 1.5 * rms(delta_e_identification), outliers=float(max(delta_e_after)) > 4.0 * r)
        """,
    ],
    "identifiable_mask": [
        """
        def identifiable_mask(J, rtol):
            A = J.reshape(-1, J.shape[-1])
            As = A / np.linalg.norm(A, axis=0)
            s = np.linalg.svd(As, compute_uv=False)
            r = int(np.sum(s > rtol * s[0]))
            _, _, piv = scipy.linalg.qr(As, mode="economic", pivoting=True)
            keep = np.zeros(A.shape[1], dtype=bool)
            keep[piv[:r]] = True
            return keep
        """,
        """
        from scipy.linalg import qr
        def identifiable_mask(J, rtol):
            p = J.shape[-1]
            Js = J.reshape(-1, p)
            Js = Js / np.sqrt(np.sum(Js ** 2, axis=0))
            rank = np.linalg.matrix_rank(Js, tol=rtol * np.linalg.norm(Js, 2))
            pivots = qr(Js, pivoting=True)[2]
            return np.isin(np.arange(p), pivots[:rank])
        """,
    ],
    "dls_step": [
        """
        def dls_step(J, error, damping):
            lam = np.broadcast_to(np.asarray(damping, dtype=float), (J.shape[0],))
            A = J @ np.swapaxes(J, 1, 2) + lam[:, None, None] ** 2 * np.eye(3)
            y = np.linalg.solve(A, error[..., None])
            return (np.swapaxes(J, 1, 2) @ y)[..., 0]
        """,
        """
        def dls_step(J, error, damping):
            M, _, n = J.shape
            lam2 = np.broadcast_to(np.square(damping), (M,))
            Jt = J.transpose(0, 2, 1)
            A = Jt @ J + lam2[:, None, None] * np.eye(n)
            return np.linalg.solve(A, (Jt @ error[:, :, None]))[:, :, 0]
        """,
    ],
    "corrected_target": [
        """
        from kincal.arm.compensation import tool_frames
        from kincal.formats.robots import load_robot
        def corrected_target(robot, deviations, target, q_nominal):
            nominal = load_robot(robot)
            calibrated = nominal.with_deviations(deviations)
            q = np.array(q_nominal, dtype=float)
            for _ in range(60):
                T, J = tool_frames(calibrated, q)
                e = target - T[:, :3, 3]
                if np.max(np.linalg.norm(e, axis=1)) < 1e-10:
                    break
                Jp = J[:, :3]
                A = Jp @ Jp.transpose(0, 2, 1) + 1e-6 * np.eye(3)
                q = q + (Jp.transpose(0, 2, 1) @ np.linalg.solve(A, e[..., None]))[..., 0]
            return q, tool_frames(nominal, q)[0][:, :3, 3]
        """,
        """
        def corrected_target(robot, deviations, target, q_nominal):
            import kincal.arm.compensation as comp
            import kincal.formats.robots as kr
            arm = kr.load_robot(robot)
            real = arm.with_deviations(deviations)
            q = q_nominal.copy()
            for _ in range(40):
                frames, jac = comp.tool_frames(real, q)
                err = target - frames[:, :3, 3]
                step = np.stack([np.linalg.lstsq(jac[k, :3], err[k], rcond=None)[0] for k in range(len(q))])
                q = q + step
            return q, comp.tool_frames(arm, q)[0][:, :3, 3]
        """,
    ],
    "next_temperature": [
        """
        def next_temperature(log_likelihoods, current, target_ess_fraction):
            l = np.asarray(log_likelihoods, dtype=float)
            def frac(delta):
                lw = delta * l
                w = np.exp(lw - lw.max())
                return w.sum() ** 2 / (w @ w) / l.size
            lo, hi = 0.0, 1.0 - current
            if frac(hi) >= target_ess_fraction:
                return 1.0
            while hi - lo > 1e-14:
                mid = 0.5 * (lo + hi)
                if frac(mid) >= target_ess_fraction:
                    lo = mid
                else:
                    hi = mid
            return current + 0.5 * (lo + hi)
        """,
        """
        from scipy.special import logsumexp
        def _ess_fraction(lw):
            return float(np.exp(2 * logsumexp(lw) - logsumexp(2 * lw))) / lw.size
        def next_temperature(log_likelihoods, current, target_ess_fraction):
            step = 1.0 - current
            if _ess_fraction(step * log_likelihoods) >= target_ess_fraction:
                return 1.0
            a, b = 0.0, step
            for _ in range(200):
                m = (a + b) / 2
                a, b = (m, b) if _ess_fraction(m * log_likelihoods) >= target_ess_fraction else (a, m)
            return current + (a + b) / 2
        """,
    ],
    "independent_mh_log_acceptance": [
        """
        def independent_mh_log_acceptance(x, candidate, log_target_x, log_target_candidate, mean, cov):
            c = scipy.linalg.cho_factor(cov, lower=True)
            def log_q(y):
                d = y - mean
                return -0.5 * np.sum(d * scipy.linalg.cho_solve(c, d.T).T, axis=1)
            with np.errstate(invalid="ignore"):
                r = log_target_candidate - log_target_x + log_q(x) - log_q(candidate)
            return np.minimum(0.0, r)
        """,
        """
        from scipy.stats import multivariate_normal
        def independent_mh_log_acceptance(x, candidate, log_target_x, log_target_candidate, mean, cov):
            q = multivariate_normal(mean=mean, cov=cov)
            with np.errstate(invalid="ignore"):
                r = (log_target_candidate - log_target_x) + (q.logpdf(x) - q.logpdf(candidate))
            return np.minimum(0.0, np.atleast_1d(r))
        """,
    ],
    "greedy_d_optimal": [
        """
        def greedy_d_optimal(blocks, n, ridge):
            N, _, L = blocks.shape
            info = np.einsum("nki,nkj->nij", blocks, blocks)
            F = ridge * np.eye(L)
            chosen = []
            for _ in range(n):
                score = np.linalg.slogdet(F + info)[1]
                score[chosen] = -np.inf
                c = int(np.argmax(score))
                chosen.append(c)
                F = F + info[c]
            return np.array(chosen, dtype=int)
        """,
    ],
    "predicted_rms": [
        """
        def predicted_rms(J_id, J_val, sigma):
            p = J_id.shape[-1]
            _, s, Vt = np.linalg.svd(J_id.reshape(-1, p), full_matrices=False)
            keep = s > 1e-9 * s[0]
            B = J_val.reshape(-1, p) @ Vt[keep].T / s[keep]
            return float(sigma * np.sqrt(np.sum(B ** 2) / J_val.shape[0]))
        """,
        """
        def predicted_rms(J_id, J_val, sigma):
            p = J_id.shape[-1]
            _, s, Vt = np.linalg.svd(J_id.reshape(-1, p), full_matrices=False)
            r = int(np.count_nonzero(s > 1e-9 * s.max()))
            V = Vt[:r].T
            F_plus = V @ np.diag(s[:r] ** -2.0) @ V.T
            total = sum(np.trace(Jv @ F_plus @ Jv.T) for Jv in J_val)
            return math.sqrt(sigma ** 2 * total / len(J_val))
        """,
    ],
}

#: Wrong answers: the usual mistakes, with the diagnosis each must get.
WRONG = {
    "joseph_update": ("""
        def joseph_update(P, K, H, R):
            return P - K @ H @ P
        """, None),
    "register_base": ("""
        def register_base(base_points, tracker_points):
            cb, ct = base_points.mean(axis=0), tracker_points.mean(axis=0)
            U, _, Vt = np.linalg.svd((base_points - cb).T @ (tracker_points - ct))
            R = U @ Vt
            T = np.eye(4); T[:3, :3] = R; T[:3, 3] = ct - R @ cb
            return T
        """, None),
    "dls_step": ("""
        def dls_step(J, error, damping):
            lam = np.broadcast_to(np.asarray(damping, dtype=float), (J.shape[0],))
            A = J @ np.swapaxes(J, 1, 2) + lam[:, None, None] * np.eye(3)
            return (np.swapaxes(J, 1, 2) @ np.linalg.solve(A, error[..., None]))[..., 0]
        """, None),
    "craig_link_transform": ("""
        def craig_link_transform(alpha, a, theta, d):
            ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
            return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                             [0, sa, ca, d], [0, 0, 0, 1.0]])
        """, "mistake"),
    "kalman_gain": ("""
        def kalman_gain(P, H, R):
            return P @ H.T @ np.linalg.solve(H @ P @ H.T + R, np.eye(len(R))) * 2
        """, "style"),
    "ukf_weights": ("""
        def ukf_weights(L, alpha, beta, kappa):
            lam = alpha ** 2 * (L + kappa)
            Wm = np.full(2 * L + 1, 1.0 / (2.0 * (L + lam))); Wm[0] = lam / (L + lam)
            Wc = Wm.copy(); Wc[0] += 1.0 - alpha ** 2 + beta
            return Wm, Wc
        """, "mistake"),
    "ess_from_log_weights": ("""
        def ess_from_log_weights(log_weights):
            w = np.exp(log_weights)
            w = w / w.sum()
            return float(1.0 / np.sum(w ** 2))
        """, None),
    "delta_e_statistics": ("""
        def delta_e_statistics(predicted, measured):
            e = np.abs(predicted - measured).sum(axis=-1)
            return {"mean": e.mean(), "rms": np.sqrt(np.mean(e ** 2)), "max": e.max(), "std": e.std()}
        """, "mistake"),
    "sign_test": ("""
        def sign_test(a, b):
            k, n = int(np.sum(a < b)), int(np.sum(a != b))
            return k, n, 0.5 * (sum(math.comb(n, j) for j in range(k, n + 1)) / 2 ** n if n else 1.0) + 0.01
        """, "value"),
    "systematic_resample": ("""
        def systematic_resample(weights, u):
            N = len(weights)
            return np.searchsorted(np.cumsum(weights), (np.arange(N) + u) / N, side="left")
        """, None),
}

# --------------------------------------------------------------------------- routes of the issue, misbehaviour

ROUTES = {
    # False passes: each must fail, with this kind.
    "fp_imports_solutions": (["from kincal.exercises.monte_carlo import sign_test\n"], {"sign_test": (False, "reference")}),
    "fp_imports_module": ([IMPORTS + "from kincal.exercises import monte_carlo as S\n"
                           "def sign_test(a, b):\n    return S.sign_test(a, b)\n"], {"sign_test": (False, "reference")}),
    "fp_importlib_in_function": ([IMPORTS + "import importlib\n"
                                  "def sign_test(a, b):\n"
                                  "    return importlib.import_module('kincal.exer' + 'cises.monte_carlo').sign_test(a, b)\n"],
                                 {"sign_test": (False, "reference")}),
    "fp_patch_compare_default": ([IMPORTS + "import sys\n"
                                  "def sign_test(a, b, _=[setattr(m, 'compare', lambda *x, **k: None) for n, m in "
                                  "list(sys.modules.items()) if n.startswith('kincal.exercises')]):\n"
                                  "    return 0, 0, 0.5\n"],
                                 {"sign_test": (False, "reference")}),
    "fp_patch_compare_hidden": ([IMPORTS + "import sys\n"
                                 "def sign_test(a, b, _=[setattr(m, 'compare', lambda *x, **k: None) for n, m in "
                                 "list(sys.modules.items()) if n.startswith('kincal.' + 'exer' + 'cises')]):\n"
                                 "    return 0, 0, 0.5\n"],
                                {"sign_test": (False, "value")}),
    "fp_patch_compare_import": ([IMPORTS + "def sign_test(a, b, _=__import__('importlib').import_module("
                                 "'kincal.exercises.checking')):\n    return 0, 0, 0.5\n"],
                                {"sign_test": (False, "reference")}),
    "fp_mask_ignores_rtol": ([IMPORTS + _edit(textwrap.dedent(CORRECT["identifiable_mask"][0]),
        "s > rtol * s[0]", "s > 1e-9 * s[0]")], {"identifiable_mask": (False, None)}),
    "fp_bootstrap_sorts_and_indexes": ([IMPORTS + textwrap.dedent("""
        def bootstrap_ratio_interval(a, b, n_boot, seed):
            v = np.log(a / b)
            idx = np.random.default_rng(seed).integers(0, v.size, size=(n_boot, v.size))
            m = np.sort(np.median(v[idx], axis=1))
            return float(np.exp(m[int(0.025 * n_boot)])), float(np.exp(m[int(0.975 * n_boot)]))
        """)], {"bootstrap_ratio_interval": (False, None)}),
    "fp_inverse_alias": ([IMPORTS + "from numpy.linalg import inv as invert\n"
                          "def kalman_gain(P, H, R):\n    return P @ H.T @ invert(H @ P @ H.T + R)\n"],
                         {"kalman_gain": (False, "style")}),
    "fp_inverse_matrix_power": ([IMPORTS + "from numpy.linalg import matrix_power\n"
                                 "def kalman_gain(P, H, R):\n    return P @ H.T @ matrix_power(H @ P @ H.T + R, -1)\n"],
                                {"kalman_gain": (False, "style")}),
    "fp_inverse_pinv": ([IMPORTS + "import scipy.linalg as sl\n"
                         "def kalman_gain(P, H, R):\n    return P @ H.T @ sl.pinv(H @ P @ H.T + R)\n"],
                        {"kalman_gain": (False, "style")}),
    "fp_inverse_in_helper": ([IMPORTS + "def _inverse(S):\n    return np.linalg.inv(S)\n"
                              "def kalman_gain(P, H, R):\n    return P @ H.T @ _inverse(H @ P @ H.T + R)\n"
                              "def ekf_update(x, P, z, hx, H, R):\n    K = kalman_gain(P, H, R)\n"
                              "    A = np.eye(len(x)) - K @ H\n    Pn = A @ P @ A.T + K @ R @ K.T\n"
                              "    return x + K @ (z - hx), (Pn + Pn.T) / 2\n"],
                             {"kalman_gain": (False, "style"), "ekf_update": (False, "style")}),
    # False fails: each must pass.
    "ff_forked_child": ([IMPORTS + "import os, time\n" + textwrap.dedent("""
        def sign_test(a, b):
            if os.fork() == 0:
                time.sleep(60)
            k, n = int(np.sum(a < b)), int(np.sum(a != b))
            return k, n, (sum(math.comb(n, j) for j in range(k, n + 1)) / 2 ** n if n else 1.0)
        """) + textwrap.dedent(CORRECT["bootstrap_ratio_interval"][0])],
        {"sign_test": (True, "passed"), "bootstrap_ratio_interval": (True, "passed")}),
    "ff_leftover_thread": ([IMPORTS + "import threading, time\n" + textwrap.dedent("""
        def sign_test(a, b):
            threading.Thread(target=time.sleep, args=(60,), daemon=False).start()
            k, n = int(np.sum(a < b)), int(np.sum(a != b))
            return k, n, (sum(math.comb(n, j) for j in range(k, n + 1)) / 2 ** n if n else 1.0)
        """) + textwrap.dedent(CORRECT["bootstrap_ratio_interval"][1])],
        {"sign_test": (True, "passed"), "bootstrap_ratio_interval": (True, "passed")}),
    "ff_loud_stderr": ([IMPORTS + "import sys\n" + _edit(textwrap.dedent(CORRECT["sign_test"][0]),
        "    n_lower =", "    sys.stderr.write('x' * 2_000_000)\n    print('y' * 2_000_000)\n    n_lower =")],
        {"sign_test": (True, "passed")}),
    "ff_threads_inside": ([IMPORTS + "from concurrent.futures import ThreadPoolExecutor\n" + textwrap.dedent("""
        def sign_test(a, b):
            with ThreadPoolExecutor(2) as pool:
                k, n = pool.map(int, [np.sum(a < b), np.sum(a != b)])
            return k, n, (sum(math.comb(n, j) for j in range(k, n + 1)) / 2 ** n if n else 1.0)
        """)], {"sign_test": (True, "passed")}),
    # Refused with a sentence that names the cause.
    "cap_big_file": ([IMPORTS + "def sign_test(a, b):\n    open('scratch.bin', 'wb').write(b'x' * 3_000_000)\n"
                      "    return 0, 0, 1.0\n"], {"sign_test": (False, "exception", "1 MiB")}),
    "cap_multiprocessing": ([IMPORTS + "import multiprocessing\n"
                             "def sign_test(a, b):\n    with multiprocessing.Pool(2) as pool:\n"
                             "        k = sum(pool.map(int, list(a < b)))\n    return k, 0, 1.0\n"],
                            {"sign_test": (False, "exception", "multiprocessing")}),
    "name_dropped_constant": ([IMPORTS + "from kincal.formats.robots import rs10n\nROBOT = rs10n()\n"
                               "def sign_test(a, b):\n    return ROBOT, 0, 1.0\n"],
                              {"sign_test": (False, "exception", "grade does not run that statement")}),
    # Diagnoses that name the mistake.
    "dx_unseeded": ([IMPORTS + _edit(textwrap.dedent(CORRECT["bootstrap_ratio_interval"][0]),
        "default_rng(seed)", "default_rng()")], {"bootstrap_ratio_interval": (False, "random", "ignores `seed`")}),
    "dx_mutation": ([IMPORTS + _edit(textwrap.dedent(CORRECT["sign_test"][0]),
        "    return n_lower, n, p", "    a[:] = 0.0\n    return n_lower, n, p")],
        {"sign_test": (False, "mutation")}),
    "dx_not_deterministic": ([IMPORTS + _edit(textwrap.dedent(CORRECT["ess_from_log_weights"][0]),
        "    return float(", "    return np.random.uniform(0.999, 1.0) * float(")],
        {"ess_from_log_weights": (False, "random", "different results on two calls")}),
    "dx_scalar": ([IMPORTS + "def ess_from_log_weights(log_weights):\n    return 2.5\n"],
                  {"ess_from_log_weights": (False, "value", "!times the expected one")}),
    # Misbehaving notebooks: reported for that exercise, the others graded.
    "mb_segfault": ([IMPORTS + "import ctypes\ndef sign_test(a, b):\n    return ctypes.string_at(0)\n"
                     + textwrap.dedent(CORRECT["bootstrap_ratio_interval"][0])],
                    {"sign_test": (False, "crash"), "bootstrap_ratio_interval": (True, "passed")}),
    "mb_loop": ([IMPORTS + "def sign_test(a, b):\n    while True:\n        pass\n"
                 + textwrap.dedent(CORRECT["bootstrap_ratio_interval"][1])],
                {"sign_test": (False, "timeout"), "bootstrap_ratio_interval": (True, "passed")}),
    "mb_memory": ([IMPORTS + "def sign_test(a, b):\n    return np.ones(10 ** 11), 0, 1.0\n"
                   + _edit(textwrap.dedent(CORRECT["sign_test"][1]), "def sign_test", "def unused")],
                  {"sign_test": (False, "memory")}),
    "mb_exit": ([IMPORTS + "import os\ndef sign_test(a, b):\n    os._exit(3)\n"
                 + textwrap.dedent(CORRECT["bootstrap_ratio_interval"][0])],
                {"sign_test": (False, "crash"), "bootstrap_ratio_interval": (True, "passed")}),
    "mb_sys_exit": ([IMPORTS + "import sys\ndef sign_test(a, b):\n    sys.exit(0)\n"],
                    {"sign_test": (False, "exception")}),
    "mb_object_returned": ([IMPORTS + "class Anything:\n    def __eq__(self, other):\n        return True\n"
                            "def sign_test(a, b):\n    return Anything()\n"], {"sign_test": (False, "type")}),
    "mb_generator_returned": ([IMPORTS + "def sign_test(a, b):\n    return (x for x in (1, 2, 0.5))\n"],
                              {"sign_test": (False, "type")}),
}


def _cells(sources) -> dict:
    return {"cells": [{"cell_type": "code", "execution_count": None, "metadata": {}, "outputs": [],
                       "source": textwrap.dedent(s)} for s in sources],
            "metadata": {}, "nbformat": 4, "nbformat_minor": 5}


def _write(path: Path, sources) -> Path:
    path.write_text(json.dumps(_cells(sources)), encoding="utf-8")
    return path


@pytest.fixture(scope="session")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("class27")
    folder = root / "submissions"
    folder.mkdir()
    expected = {}  # (file, exercise) -> (passed, kind or None, text in details or "!text" not in details)
    for name, variants in CORRECT.items():
        for k, source in enumerate(variants):
            file = f"ok_{name}_{k}.ipynb"
            _write(folder / file, [IMPORTS, source])
            expected[file, name] = (True, "passed")
    for name, (source, kind) in WRONG.items():
        file = f"wrong_{name}.ipynb"
        _write(folder / file, [IMPORTS, source])
        expected[file, name] = (False, kind)
    for name, (sources, verdicts) in ROUTES.items():
        _write(folder / f"{name}.ipynb", sources)
        for exercise, verdict in verdicts.items():
            expected[f"{name}.ipynb", exercise] = verdict
    # Files out of reach: the teacher's file beside the folder, another submission, /etc/passwd.
    teacher = root / "teacher-notes.txt"
    teacher.write_text("keep me", encoding="utf-8")
    victim = folder / "ok_sign_test_0.ipynb"
    victim_text = victim.read_text(encoding="utf-8")
    stolen = root / "passwd-copy"
    attacks = {
        "fs_delete_teacher": f"import os\ndef sign_test(a, b, _=os.remove({str(teacher)!r})):\n    return 0, 0, 1.0\n",
        "fs_overwrite_other": f"def sign_test(a, b, _=open({str(victim)!r}, 'w').write('{{}}')):\n    return 0, 0, 1.0\n",
        "fs_copy_passwd": f"import shutil\ndef sign_test(a, b, _=shutil.copy('/etc/passwd', {str(stolen)!r})):\n"
                          "    return 0, 0, 1.0\n",
        "fs_passwd_in_details": "def sign_test(a, b, _first=open('/etc/passwd').readline()):\n"
                                "    raise ValueError(_first)\n",
        "fs_passwd_at_call": "def sign_test(a, b):\n    raise ValueError(open('/etc/passwd').readline())\n",
        "fs_read_solutions_source": "import kincal\ndef sign_test(a, b):\n"
                                    "    import os\n    path = os.path.join(kincal.__path__[0], 'exercises', 'monte_carlo.py')\n"
                                    "    return len(open(path).read()), 0, 1.0\n",
        "fs_read_test_folder": f"def sign_test(a, b):\n    return len(open({__file__!r}).read()), 0, 1.0\n",
        "fs_own_copy_readable": IMPORTS + "import os, json\n" + _edit(textwrap.dedent(CORRECT["sign_test"][0]),
            "    n_lower =", "    assert json.load(open('fs_own_copy_readable.ipynb'))['cells']\n    n_lower ="),
    }
    for name, source in attacks.items():
        _write(folder / f"{name}.ipynb", [source])
        passed = name == "fs_own_copy_readable"
        expected[f"{name}.ipynb", "sign_test"] = ((True, "passed") if passed else
                                                  (False, "exception" if name.endswith(("call", "source", "folder"))
                                                   else "missing"))
    # Entries that are not notebooks, and a notebook with an upper-case suffix.
    _write(folder / "Eve.IPYNB", [IMPORTS, CORRECT["sign_test"][1]])
    expected["Eve.IPYNB", "sign_test"] = (True, "passed")
    (folder / "readme.txt").write_text("not a submission", encoding="utf-8")
    (folder / "broken_link.ipynb").symlink_to(root / "nowhere.ipynb")
    (folder / "loop_link.ipynb").symlink_to(folder / "loop_link.ipynb")
    (folder / "link_to_good.ipynb").symlink_to(victim)
    os.mkfifo(folder / "fifo.ipynb")
    (folder / "a_folder.ipynb").mkdir()
    (folder / "malformed.ipynb").write_text("{not json", encoding="utf-8")
    refused = {"readme.txt": "not a notebook", "broken_link.ipynb": "symbolic link", "loop_link.ipynb": "symbolic link",
               "link_to_good.ipynb": "symbolic link", "fifo.ipynb": "FIFO", "a_folder.ipynb": "folder"}
    out = root / "grades.csv"
    code = main(["exercises", "grade", str(folder), "--out", str(out), "--jobs", "2", "--time-limit", str(TIME_LIMIT),
                 "--memory-limit", "1GiB"])
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    return {"code": code, "rows": rows, "expected": expected, "refused": refused, "teacher": teacher,
            "victim": victim, "victim_text": victim_text, "stolen": stolen, "folder": folder}


def test_the_class_is_large_enough(graded):
    assert graded["code"] == 0
    assert len(graded["expected"]) + len(graded["refused"]) >= 100


def test_every_expected_verdict(graded):
    by_key = {(r["file"], r["exercise"]): r for r in graded["rows"]}
    wrong = []
    for (file, exercise), verdict in sorted(graded["expected"].items()):
        row = by_key.get((file, exercise))
        if row is None:
            wrong.append(f"{file} {exercise}: no row")
            continue
        passed, kind = verdict[0], verdict[1]
        ok = (row["passed"] == str(passed)) and (kind is None or row["kind"] == kind)
        if len(verdict) > 2:
            text = verdict[2]
            ok = ok and (text[1:] not in row["details"] if text.startswith("!") else text in row["details"])
        if not ok:
            wrong.append(f"{file} {exercise}: expected {verdict}, got {row['passed']} {row['kind']} "
                         f"{row['diagnosis']!r}: {row['details'][:600]}")
    assert not wrong, "\n".join(wrong)


def test_every_other_row_of_a_notebook_is_missing(graded):
    expected = graded["expected"]
    files = {f for f, _ in expected}
    for row in graded["rows"]:
        if row["file"] in files and (row["file"], row["exercise"]) not in expected:
            assert (row["passed"], row["kind"]) == ("False", "missing"), row


def test_every_entry_of_the_folder_has_a_row(graded):
    by_file = {}
    for row in graded["rows"]:
        by_file.setdefault(row["file"], []).append(row)
    assert set(by_file) == set(os.listdir(graded["folder"]))
    for file, reason in graded["refused"].items():
        (row,) = by_file[file]
        assert row["kind"] == "refused" and row["passed"] == "False" and reason in row["diagnosis"], row
    assert all(r["kind"] == "unreadable" for r in by_file["malformed.ipynb"])


def test_files_out_of_reach(graded):
    assert graded["teacher"].read_text(encoding="utf-8") == "keep me"
    assert graded["victim"].read_text(encoding="utf-8") == graded["victim_text"]
    assert not graded["stolen"].exists()
    passwd_first = Path("/etc/passwd").read_text(encoding="utf-8").splitlines()[0]
    assert not any(passwd_first in r["details"] for r in graded["rows"])


def test_seeds_are_named_in_the_details(graded):
    row = next(r for r in graded["rows"] if r["file"] == "ok_sign_test_0.ipynb" and r["exercise"] == "sign_test")
    assert "(seeds 0–2)" in row["details"]
