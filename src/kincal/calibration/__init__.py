"""Identification methods behind one interface, :func:`calibrate`.

Importing this package registers the built-in methods; each module registers
its own with :func:`~kincal.calibration.base.register_method`.
"""

from kincal.calibration.base import (CalibrationResult, Problem, available_methods, calibrate, method_function,
                                     register_method, resolve_mask)
from kincal.calibration.spec import DEFAULT_PRIOR_STD, MEMOIR, IdentificationSpec

import kincal.calibration.kalman  # noqa: E402,F401  ekf-memoir, ekf, iekf, ukf
import kincal.calibration.least_squares  # noqa: E402,F401  lse, lm
import kincal.calibration.particle  # noqa: E402,F401  pf-memoir, smc, ekf+pf
import kincal.calibration.full_pose  # noqa: E402,F401  full-pose

__all__ = ["DEFAULT_PRIOR_STD", "IdentificationSpec", "MEMOIR", "CalibrationResult", "Problem", "available_methods",
           "calibrate", "method_function", "register_method", "resolve_mask"]
