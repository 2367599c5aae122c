"""3D maps as mixtures: the HMG function (eq. 10-11), HMGM and GMM models learned by EM (eq. 12-13)."""

from cimloc.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "cimloc.maps.errors": ("MapError",),
        "cimloc.maps.hmgm": ("HMGM",),
        "cimloc.maps.gmm": ("GMM",),
        "cimloc.maps.hmg": (
            "gaussian_like_exponent",
            "log_gaussian_like",
            "log_hmg",
            "log_hmg3_nb",
            "gaussian_like_exponent_nb",
            "widths_from_device",
        ),
    },
)
