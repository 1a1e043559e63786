"""Pure Kalman-filter step functions (Chapter II of the memoir).

Nothing here knows about robots: states are flat vectors ``x (n,)`` with
covariances ``P (n, n)``, measurements ``z (m,)`` with covariances ``R (m, m)``.
The calibration methods in :mod:`kincal.calibration.kalman` drive them.

* :mod:`kincal.kalman.linear` — KF/EKF predict and update, (II.1)–(II.16),
  Joseph-form covariance update, innovation, its covariance and the NIS.
* :mod:`kincal.kalman.ukf` — unscented transform sigma points and weights,
  (II.24)–(II.38), and the UKF measurement update.
"""

from kincal.kalman.linear import (
    KalmanUpdate,
    check_covariance,
    kf_predict,
    kf_update,
    symmetrise,
)
from kincal.kalman.ukf import (
    UnscentedWeights,
    memoir_kappa,
    sigma_points,
    ukf_update,
    unscented_weights,
)

__all__ = [
    "KalmanUpdate",
    "UnscentedWeights",
    "check_covariance",
    "kf_predict",
    "kf_update",
    "memoir_kappa",
    "sigma_points",
    "symmetrise",
    "ukf_update",
    "unscented_weights",
]
