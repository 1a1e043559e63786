"""Pure Kalman-filter step functions (Chapter II of the memoir).

Nothing here knows about robots: states ``x (n,)`` with covariances ``P (n, n)``,
measurements ``z (m,)`` with covariances ``R (m, m)``; the calibration methods of
:mod:`kincal.calibration.kalman` drive them.

* :mod:`kincal.kalman.linear` — KF/EKF predict and update, (II.1)–(II.16),
  Joseph-form covariance update, innovation, its covariance and the NIS.
* :mod:`kincal.kalman.ukf` — unscented sigma points and weights and the UKF
  update, (II.24)–(II.38).
* :mod:`kincal.kalman.compiled` — the m = 3 updates of both, compiled.
"""

from kincal.kalman.linear import KalmanUpdate, check_covariance, kf_predict, kf_update, symmetrise
from kincal.kalman.ukf import UnscentedWeights, memoir_kappa, sigma_points, ukf_update, unscented_weights

__all__ = ["KalmanUpdate", "UnscentedWeights", "check_covariance", "kf_predict", "kf_update", "memoir_kappa",
           "sigma_points", "symmetrise", "ukf_update", "unscented_weights"]
