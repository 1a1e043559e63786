"""Particle methods: resampling, position likelihoods, the memoir's filter and a tempered SMC sampler.

* :mod:`~kincal.particles.resampling` — systematic, stratified, multinomial and
  (unbiased) residual resampling; ESS; log-sum-exp weight normalisation.
* :mod:`~kincal.particles.likelihood` — Gaussian, Student-t and
  Gaussian-with-outliers log-likelihoods of position residuals.
* :mod:`~kincal.particles.cloud` — Gaussian reference densities, weighted
  means, covariances and credible intervals.
* :mod:`~kincal.particles.filter` — the sequential bootstrap filter of the
  memoir (III.14)–(III.22), with collapse diagnostics (:mod:`~kincal.particles.draws`:
  its counter-based random walk).
* :mod:`~kincal.particles.smc` — an SMC sampler with adaptive tempering and
  Metropolis moves (Chopin 2002; Del Moral, Doucet & Jasra 2006).
* :mod:`~kincal.particles.laplace` — the Laplace approximation the SMC sampler
  starts from and proposes with.
"""

from kincal.particles.cloud import Gaussian, summarize_cloud, weighted_mean_cov, weighted_quantiles
from kincal.particles.filter import FilterRun, ParticleCollapseWarning, bootstrap_filter
from kincal.particles.laplace import LaplaceFit, laplace_approximation
from kincal.particles.likelihood import LIKELIHOODS, PositionLikelihood
from kincal.particles.resampling import (RESAMPLERS, effective_sample_size, get_resampler, multinomial_resample,
                                         normalize_log_weights, residual_resample, stratified_resample,
                                         systematic_resample)
from kincal.particles.smc import SMCRun, TemperingWarning, next_temperature, smc_sampler

__all__ = ["FilterRun", "Gaussian", "LIKELIHOODS", "LaplaceFit", "ParticleCollapseWarning", "PositionLikelihood",
           "RESAMPLERS", "SMCRun", "TemperingWarning", "bootstrap_filter", "effective_sample_size", "get_resampler",
           "laplace_approximation", "multinomial_resample", "next_temperature", "normalize_log_weights",
           "residual_resample", "smc_sampler", "stratified_resample", "summarize_cloud", "systematic_resample",
           "weighted_mean_cov", "weighted_quantiles"]
