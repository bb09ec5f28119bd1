"""The vehicle's parameters: the coefficient fits of Section 2, the
parameters' units, ranges and sources (:data:`PARAMETER_INFO`), and
:class:`VehicleParameters`, validated on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Final

ATMOSPHERES = ("constant", "exponential")

# Coefficient fits as printed in Section 2 (angles in rad).
# Final: compiled, each is a C constant rather than a module-dict lookup.
CL_ALPHA: Final = 0.6203
CD_ALPHA2: Final = 0.6450
CD_ALPHA: Final = 0.0043378
CD_0: Final = 0.003772
CT_LOW_SLOPE: Final = 0.02576             # C_T = 0.02576 beta,            beta <= 1
CT_HIGH_OFFSET: Final = 0.0224            # C_T = 0.0224 + 0.00336 beta,   beta > 1
CT_HIGH_SLOPE: Final = 0.00336
CM_ALPHA2_PAPER: Final = 0.035            # as printed; the literature uses -0.035
CM_ALPHA2_LITERATURE: Final = -0.035
CM_ALPHA: Final = 0.036617
CM_0: Final = 5.3261e-6
CMQ_ALPHA2: Final = -6.796
CMQ_ALPHA: Final = 0.3015
CMQ_0: Final = -0.2289


@dataclass(frozen=True)
class Parameter:
    """Metadata of one vehicle parameter: unit, physical range, description, source.

    The range is what the model accepts (a value outside it is refused with
    a message naming it), chosen wide: it rejects the impossible (m <= 0,
    negative density), not the unusual.
    """

    unit: str
    minimum: float
    maximum: float
    description: str
    source: str = ""


# FMI 2.0's min is inclusive: a parameter that must be strictly positive
# declares the smallest positive double as its minimum, so the declared range
# is exactly what the model accepts (and a scenario checker refuses 0).
POSITIVE = math.ulp(0.0)

# The cruise point of the paper's Section 4 (Mach 15 at 110,000 ft): the
# initial condition, the trim point and the command levels every default
# starts from (plant, controllers' start values, command generator, docs).
CRUISE_V = 15060.0     # ft/s
CRUISE_H = 110000.0    # ft

# Where the default values come from (docs/plant.md has the discussion).
_REF5 = ("not printed in the paper (Sec. 4 cites its ref. [5]); the generic hypersonic "
         "vehicle's published value (Wang and Stengel 2000)")
_PAPER = "paper Sec. 2"
_OURS = "our choice, docs/plant.md"


# One definition of every parameter's unit, range and meaning, used by the
# dataclass validation, the FMU's variable registration and the docs.
PARAMETER_INFO: dict[str, Parameter] = {
    "m": Parameter("slug", 1.0, 1e6, "vehicle mass", _REF5),
    "Iyy": Parameter("slug.ft2", 1.0, 1e10, "pitch moment of inertia", _REF5),
    "S": Parameter("ft2", 1e-3, 1e5, "reference area", _REF5),
    "cbar": Parameter("ft", 1e-3, 1e4, "mean aerodynamic chord", _REF5),
    "ce": Parameter("1/rad", -1.0, 1.0, "elevator effectiveness, C_M(delta_e) = ce (delta_e - alpha)", _REF5),
    "mu": Parameter("ft3/s2", 1e15, 1e17, "gravitational constant of the Earth", _REF5),
    "Re": Parameter("ft", 1e6, 1e8, "radius of the Earth, r = h + Re", _REF5),
    "rho0": Parameter("slug/ft3", 1e-9, 1e-2, "air density (constant atmosphere), or density at h_atm (exponential)",
                      "the 110,000 ft value; " + _REF5),
    "h_atm": Parameter("ft", 0.0, 3e5, "reference altitude of the exponential atmosphere",
                       "the cruise altitude, " + _OURS),
    "hs": Parameter("ft", 1e3, 1e5, "scale height of the exponential atmosphere",
                    "fit to sea level and 110,000 ft, " + _OURS),
    "cm_alpha2": Parameter("1/rad2", -1.0, 1.0, "alpha^2 coefficient of C_M(alpha); paper +0.035, literature -0.035",
                           _PAPER + " (as printed)"),
    "zeta": Parameter("1", 1e-3, 10.0, "engine damping ratio, eq. (21)", _REF5),
    "omega_n": Parameter("rad/s", 1e-2, 1e3, "engine natural frequency, eq. (21)", _REF5),
    "delta_e_min": Parameter("rad", -math.pi / 2, 0.0, "lower elevator deflection limit", _OURS),
    "delta_e_max": Parameter("rad", 0.0, math.pi / 2, "upper elevator deflection limit", _OURS),
    "beta_c_min": Parameter("1", 0.0, 10.0, "lower throttle command limit", _OURS),
    "beta_c_max": Parameter("1", 0.0, 10.0, "upper throttle command limit", _OURS),
}


@dataclass(frozen=True)
class VehicleParameters:
    """Parameters of the vehicle, its atmosphere, engine and actuator limits.

    Defaults are the paper's (Section 2 and Section 4, after [5] and [19]).
    The actuator limits are not in the paper: elevator +-20 deg and throttle
    command [0, 2] are our choice, documented in ``docs/plant.md``.

    Attributes
    ----------
    m : float
        Mass [slug].
    Iyy : float
        Pitch moment of inertia [slug ft^2].
    S : float
        Reference area [ft^2].
    cbar : float
        Mean aerodynamic chord [ft].
    ce : float
        Elevator effectiveness [1/rad].
    mu : float
        Gravitational constant [ft^3/s^2].
    Re : float
        Earth radius [ft]; r = h + Re.
    rho0 : float
        Air density [slug/ft^3]: the constant atmosphere's value (that of
        110,000 ft), or the density at ``h_atm`` of the exponential one.
    atmosphere : str
        ``"constant"`` (the paper's) or ``"exponential"``:
        rho = rho0 exp(-(h - h_atm)/hs).
    h_atm, hs : float
        Reference altitude and scale height of the exponential atmosphere [ft].
        hs = 24,000 ft matches the sea-level density 0.002377 slug/ft^3 to
        rho0 at 110,000 ft.
    cm_alpha2 : float
        alpha^2 coefficient of C_M(alpha) [1/rad^2]; the paper prints +0.035.
    eq1_as_printed : bool
        False (default): eq. (1) with (T cos alpha - D) / m, the dimensionally
        consistent form of the literature.  True: as the paper prints it,
        (T cos alpha - D) / (m V), whose units are 1/s, not ft/s^2; kept
        reachable for comparison (docs/plant.md).
    zeta, omega_n : float
        Engine damping ratio [1] and natural frequency [rad/s], eq. (21).
    delta_e_min, delta_e_max : float
        Elevator deflection limits [rad].
    beta_c_min, beta_c_max : float
        Throttle command limits [1].
    """

    m: float = 9375.0
    Iyy: float = 7.0e6
    S: float = 3603.0
    cbar: float = 80.0
    ce: float = 0.0292
    mu: float = 1.39e16
    Re: float = 20_903_500.0
    rho0: float = 0.24325e-4
    atmosphere: str = "constant"
    h_atm: float = CRUISE_H
    hs: float = 24_000.0
    cm_alpha2: float = CM_ALPHA2_PAPER
    eq1_as_printed: bool = False
    zeta: float = 0.7
    omega_n: float = 20.0
    delta_e_min: float = -math.radians(20.0)
    delta_e_max: float = math.radians(20.0)
    beta_c_min: float = 0.0
    beta_c_max: float = 2.0

    def __post_init__(self):
        check_parameters(self)

    def replace(self, **changes) -> "VehicleParameters":
        """Return a copy with ``changes`` applied (validated)."""
        return replace(self, **changes)


def check_parameters(p: VehicleParameters) -> None:
    """Raise ``ValueError`` naming the first parameter outside its physical range."""
    if p.atmosphere not in ATMOSPHERES:
        raise ValueError(f"atmosphere = {p.atmosphere!r}: expected one of {ATMOSPHERES}")
    if not isinstance(p.eq1_as_printed, bool):
        raise ValueError(f"eq1_as_printed = {p.eq1_as_printed!r}: expected True or False")
    for f in fields(p):
        if f.name not in PARAMETER_INFO:
            continue
        value = getattr(p, f.name)
        info = PARAMETER_INFO[f.name]
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{f.name} = {value!r}: must be a finite number [{info.unit}]")
        if not info.minimum <= value <= info.maximum:
            raise ValueError(
                f"{f.name} = {value!r} [{info.unit}] is outside its physical range "
                f"[{info.minimum:g}, {info.maximum:g}] ({info.description})"
            )
    if p.delta_e_min >= p.delta_e_max:
        raise ValueError(f"delta_e_min = {p.delta_e_min!r} must be below delta_e_max = {p.delta_e_max!r}")
    if p.beta_c_min >= p.beta_c_max:
        raise ValueError(f"beta_c_min = {p.beta_c_min!r} must be below beta_c_max = {p.beta_c_max!r}")
