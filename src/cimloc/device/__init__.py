"""The floating-gate inverter: ngspice netlists and analyses, fits, compact model, device cards.

- :mod:`cimloc.device.spice`: netlists of the Fig. 3a inverter, running ngspice;
- :mod:`cimloc.device.analyses`: DC, programming, 2-D/3-D, transient, sensitivity and
  Monte Carlo analyses (Fig. 3, Fig. 12a);
- :mod:`cimloc.device.fit`: eq. 10 / eq. 11 / compact-model fits and their errors;
- :mod:`cimloc.device.model`: the compact model (eq. 6-9) and the card's eq. 11 current;
- :mod:`cimloc.device.card`: :class:`DeviceCard` and the shipped default cards;
- :mod:`cimloc.device.characterize`: all of it for one design point;
- :mod:`cimloc.device.plots`: Fig. 3(b)-(e) and Fig. 12(a).

Importing this package does not need ngspice; only running analyses does.
"""

from cimloc.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "cimloc.device.card": ("DeviceCard", "load_default_card"),
        "cimloc.device.spice": ("InverterSpec", "TRANSISTORS", "INPUTS"),
        "cimloc.device.errors": ("SpiceError", "NgspiceNotFound", "ModelFileNotFound", "DeviceInputError"),
    },
)
