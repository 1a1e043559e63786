"""Monte Carlo study of the identification methods.

- :mod:`kincal.study.spec` — what a trial is (:class:`TrialSpec`), its key and seeds;
- :mod:`kincal.study.trial` — :func:`run_trial`: simulate, calibrate, measure;
- :mod:`kincal.study.engine` — :func:`run_study`: parallel (joblib, Dask), cached, resumable;
- :mod:`kincal.study.design` — the study grids at sizes ``ci``, ``book`` and ``full``;
- :mod:`kincal.study.summary` — tables;
- :mod:`kincal.study.claims` — the memoir's claims tested with explicit decision rules.
"""

from kincal.study.engine import TrialCache, records_to_frame, run_study, without_timings
from kincal.study.spec import NOISE_MODELS, TRUTHS, VARIANTS, TrialSpec, data_seed, trial
from kincal.study.trial import run_trial

__all__ = ["NOISE_MODELS", "TRUTHS", "TrialCache", "TrialSpec", "VARIANTS", "data_seed", "records_to_frame",
           "run_study", "run_trial", "trial", "without_timings"]
