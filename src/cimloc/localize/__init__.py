"""The 6-DoF particle filter of the paper (Sec. II and IV, eq. 1-5 and 15) over any likelihood backend.

- :mod:`.particles` -- the weighted pose hypotheses; :mod:`.motion` -- random walk and noisy
  odometry (eq. 4a); :mod:`.initialization` -- global (free space, IMU gravity prior) and local;
- :mod:`.backends` -- the ``log_likelihood(points (K, N, 3)) -> (K,)`` protocol: float maps
  (gmm, hmgm), the emulated CIM array, the outlier-robust mixture;
- :mod:`.weighting` (eq. 15, Bayesian), :mod:`.tempering`, :mod:`.resampling` (four schemes,
  ESS, KLD), :mod:`.recovery` (alpha_slow / alpha_fast injection);
- :mod:`.config` -- the filter's grouped settings; :mod:`.filter` -- :class:`ParticleFilter`;
  :mod:`.estimates` -- mean, best, bounds, covariance;
- :mod:`.run` -- runs over sequences; :mod:`.outputs` -- their output files; :mod:`.metrics`, :mod:`.plots`;
- :mod:`.pipeline` -- backends over a fitted map (the array in the map's CIM mode,
  :mod:`cimloc.cim.modes`) and reading maps back.
"""

from cimloc.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "cimloc.localize.resampling": (
            "RESAMPLERS",
            "effective_sample_size",
            "get_resampler",
            "kld_particle_count",
            "kld_resample",
            "multinomial",
            "residual",
            "stratified",
            "systematic",
        ),
        "cimloc.localize.weighting": ("bayesian_weights", "inverse_model_score_weights"),
        "cimloc.localize.backends": ("CimLikelihood", "LikelihoodBackend", "MapLikelihood", "RobustLikelihood"),
        "cimloc.localize.estimates": ("PoseEstimate", "estimate_pose"),
        "cimloc.localize.config": ("FilterConfig",),
        "cimloc.localize.filter": ("ParticleFilter",),
        "cimloc.localize.initialization": ("FreeSpace", "global_particles", "local_particles", "simulate_imu_gravity"),
        "cimloc.localize.metrics": ("ate_rmse", "convergence_frame", "trajectory_metrics"),
        "cimloc.localize.motion": ("MOTIONS", "AdaptiveMotion", "NoisyOdometry", "RandomWalk", "make_motion"),
        "cimloc.localize.particles": ("ParticleSet",),
        "cimloc.localize.run": ("LocalizationRun", "RunSettings", "localize_sequence"),
        "cimloc.localize.outputs": ("write_run",),
    },
)
