"""3D maps as mixtures: the HMG function (eq. 10-11), HMGM and GMM models learned by EM (eq. 12-13)."""

from cimloc.maps.errors import MapError
from cimloc.maps.gmm import GMM
from cimloc.maps.hmg import (
    gaussian_like_exponent,
    gaussian_like_exponent_nb,
    log_gaussian_like,
    log_hmg,
    log_hmg3_nb,
    widths_from_device,
)
from cimloc.maps.hmgm import HMGM

__all__ = [
    "MapError",
    "HMGM",
    "GMM",
    "gaussian_like_exponent",
    "log_gaussian_like",
    "log_hmg",
    "log_hmg3_nb",
    "gaussian_like_exponent_nb",
    "widths_from_device",
]
