"""The 6-DoF particle filter of the paper (Sec. II and IV, eq. 1-5 and 15) over any likelihood backend.

- :mod:`.particles` -- the weighted pose hypotheses; :mod:`.motion` -- random walk and noisy
  odometry (eq. 4a); :mod:`.initialization` -- global (free space, IMU gravity prior) and local;
- :mod:`.backends` -- the ``log_likelihood(points (K, N, 3)) -> (K,)`` protocol: float maps
  (gmm, hmgm), the emulated CIM array, the outlier-robust mixture;
- :mod:`.weighting` (eq. 15, Bayesian), :mod:`.tempering`, :mod:`.resampling` (four schemes,
  ESS, KLD), :mod:`.recovery` (alpha_slow / alpha_fast injection);
- :mod:`.config` -- the filter's grouped settings; :mod:`.filter` -- :class:`ParticleFilter`;
  :mod:`.estimates` -- mean, best, bounds, covariance;
- :mod:`.run` -- runs over sequences and their output files; :mod:`.metrics`, :mod:`.plots`;
- :mod:`.pipeline` -- backends over a fitted map (the array in the map's CIM mode,
  :mod:`cimloc.cim.modes`) and reading maps back.
"""

from cimloc.localize.backends import CimLikelihood, LikelihoodBackend, MapLikelihood, RobustLikelihood
from cimloc.localize.config import FilterConfig
from cimloc.localize.estimates import PoseEstimate, estimate_pose
from cimloc.localize.filter import ParticleFilter
from cimloc.localize.initialization import FreeSpace, global_particles, local_particles, simulate_imu_gravity
from cimloc.localize.metrics import ate_rmse, convergence_frame, trajectory_metrics
from cimloc.localize.motion import NoisyOdometry, RandomWalk
from cimloc.localize.particles import ParticleSet
from cimloc.localize.resampling import (
    RESAMPLERS,
    effective_sample_size,
    get_resampler,
    kld_particle_count,
    kld_resample,
    multinomial,
    residual,
    stratified,
    systematic,
)
from cimloc.localize.run import LocalizationRun, RunSettings, localize_sequence, write_run
from cimloc.localize.weighting import bayesian_weights, inverse_model_score_weights

__all__ = [
    "RESAMPLERS",
    "effective_sample_size",
    "get_resampler",
    "kld_particle_count",
    "kld_resample",
    "multinomial",
    "residual",
    "stratified",
    "systematic",
    "bayesian_weights",
    "inverse_model_score_weights",
    "CimLikelihood",
    "LikelihoodBackend",
    "MapLikelihood",
    "RobustLikelihood",
    "PoseEstimate",
    "estimate_pose",
    "FilterConfig",
    "ParticleFilter",
    "FreeSpace",
    "global_particles",
    "local_particles",
    "simulate_imu_gravity",
    "ate_rmse",
    "convergence_frame",
    "trajectory_metrics",
    "NoisyOdometry",
    "RandomWalk",
    "ParticleSet",
    "LocalizationRun",
    "RunSettings",
    "localize_sequence",
    "write_run",
]
