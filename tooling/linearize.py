"""``python build.py linearize``: the vehicle's modes, read through FMI.

Trims the vehicle (:func:`plant.model.trim`, the cruise point by default),
instantiates the HypersonicVehicle FMU as FMI 2.0 Model Exchange in fmpy
(``fmpy.fmi2.FMU2Model``), sets the trim state and inputs, reads A = d der(x)
/ dx and B = d der(x) / du column by column from
``fmi2GetDirectionalDerivative`` (the FMU's exact Jacobian,
:func:`plant.model.linearization`), and prints the modes: eigenvalue,
damping, natural frequency, and the time to double of an unstable one.
python-control holds the state-space model and computes damping and
natural frequency (``control.damp``); the modes are named from the
eigenvectors (:func:`mode_name`).  ``docs/plant.md`` has the cruise
point's modes.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from plant import model

# The runtime (plant) is imported by the functions that use it, never when
# the CLI builds its parser: a runtime package the CLI process imported from
# the source tree would make every FMU it loads later run interpreted
# (fmu_common/native/bootstrap.py), `python build.py run` included.

FMU_NAME = "HypersonicVehicle"


@dataclass(frozen=True)
class Mode:
    """One eigenvalue of A with its mode's name, damping and natural frequency."""

    name: str
    eigenvalue: complex
    damping: float
    natural_frequency: float     # rad/s

    @property
    def time_to_double(self) -> float | None:
        """ln 2 / Re(lambda) [s] for an unstable mode, else None."""
        return math.log(2.0) / self.eigenvalue.real if self.eigenvalue.real > 0.0 else None


def fmu_jacobian(fmu: Path, trim: model.Trim):
    """A (7 x 7) and B (7 x 2) of the Model Exchange FMU at ``trim``, from its
    directional derivatives (one call per known, unit seed)."""
    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Model

    from plant import model

    md = read_model_description(str(fmu))
    if md.modelExchange is None:
        raise ValueError(f"{fmu} offers no Model Exchange (rebuild: python build.py build)")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    states = [vr[n] for n in model.STATE_NAMES]
    derivatives = [vr[f"der({n})"] for n in model.STATE_NAMES]
    inputs = [vr[n] for n in model.INPUT_NAMES]
    folder = extract(str(fmu), tempfile.mkdtemp(prefix="linearize-"))
    instance = FMU2Model(guid=md.guid, unzipDirectory=folder,
                         modelIdentifier=md.modelExchange.modelIdentifier, instanceName="linearize")
    try:
        instance.instantiate()
        try:
            instance.setupExperiment(startTime=0.0)
            v, h = trim.state[model.V], trim.state[model.H]
            instance.setReal([vr["V0"], vr["h0"]], [v, h])
            instance.enterInitializationMode()
            instance.exitInitializationMode()
            while instance.newDiscreteStates()[0]:
                pass
            instance.enterContinuousTimeMode()
            instance.setContinuousStates((ctypes.c_double * len(states))(*trim.state), len(states))
            instance.setReal(inputs, [trim.delta_e, trim.beta])
            A = np.array([instance.getDirectionalDerivative(derivatives, [s], [1.0]) for s in states]).T
            B = np.array([instance.getDirectionalDerivative(derivatives, [u], [1.0]) for u in inputs]).T
            instance.terminate()
        finally:
            instance.freeInstance()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return A, B


def mode_name(vector) -> str:
    """The mode an eigenvector belongs to, by its largest state, each state
    scaled by its nominal (:data:`plant.model.STATE_NOMINALS`): the engine
    (beta, beta_dot), the short period (alpha, q), else the phugoid (an
    oscillatory pair in V, gamma, h) or the height mode (a real root)."""
    from plant import model

    size = [abs(c) / n for c, n in zip(vector, model.STATE_NOMINALS)]
    largest = max(range(len(size)), key=size.__getitem__)
    if largest in (model.BETA, model.BETA_DOT):
        return "engine"
    if largest in (model.ALPHA, model.Q):
        return "short period"
    return "phugoid" if any(abs(complex(c).imag) > 0.0 for c in vector) else "height mode"


def modes(A) -> list[Mode]:
    """The modes of A (python-control's damping and natural frequency), ordered
    short period, phugoid, height mode, engine."""
    from plant import model

    import control
    import numpy as np

    system = control.ss(A, np.zeros((len(A), 1)), np.eye(len(A)), np.zeros((len(A), 1)),
                        states=list(model.STATE_NAMES))
    wn, zeta, poles = control.damp(system, doprint=False)
    values, vectors = np.linalg.eig(A)
    found = []
    for w, z, pole in zip(wn, zeta, poles):
        k = int(np.argmin(np.abs(values - pole)))
        found.append(Mode(mode_name(vectors[:, k]), complex(pole), float(z), float(w)))
    order = ("short period", "phugoid", "height mode", "engine")
    return sorted(found, key=lambda m: (order.index(m.name), -m.eigenvalue.real, -m.eigenvalue.imag))


def report(V: float, h: float, fmu: Path) -> str:
    """The printout of ``build.py linearize``."""
    from plant import model

    trim = model.trim(V, h, model.VehicleParameters())
    A, _ = fmu_jacobian(fmu, trim)
    lines = [f"trim at V = {V:g} ft/s, h = {h:g} ft: alpha = {math.degrees(trim.alpha):.4f} deg, "
             f"delta_e = {math.degrees(trim.delta_e):.4f} deg, beta = {trim.beta:.5f}",
             f"A, B from fmi2GetDirectionalDerivative of {fmu.name} (Model Exchange)",
             f"{'mode':<13} {'eigenvalue [1/s]':>30} {'damping':>10} {'wn [rad/s]':>12} "
             f"{'time to double [s]':>19}"]
    for m in modes(A):
        ev = m.eigenvalue
        text = f"{ev.real:.6g}" if ev.imag == 0.0 else f"{ev.real:.6g} {'+-'[ev.imag < 0]} {abs(ev.imag):.6g}j"
        double = m.time_to_double
        lines.append(f"{m.name:<13} {text:>30} {m.damping:>10.4g} {m.natural_frequency:>12.6g} "
                     f"{'' if double is None else f'{double:.4g}':>19}")
    return "\n".join(lines)


def add_linearize_parser(sub) -> None:
    p = sub.add_parser("linearize", help="trim the vehicle and print its modes, from the Model "
                                         "Exchange FMU's directional derivatives")
    p.add_argument("--V", type=float, help="trim airspeed [ft/s] (default: the cruise point's, "
                   "plant.model.CRUISE_V)")
    p.add_argument("--h", type=float, help="trim altitude [ft] (default: the cruise point's, "
                   "plant.model.CRUISE_H)")
    p.set_defaults(func=cmd_linearize)


def cmd_linearize(args) -> int:
    from tooling.build import FMU_DIR, build_all
    from tooling.cli_common import EXIT_OK, EXIT_USAGE, err

    from plant import model

    build_all(log=lambda *_: None)
    V = model.CRUISE_V if args.V is None else args.V
    h = model.CRUISE_H if args.h is None else args.h
    try:
        print(report(V, h, FMU_DIR / f"{FMU_NAME}.fmu"))
    except ValueError as exc:          # no trim there: one line
        err(str(exc), prefix="linearize")
        return EXIT_USAGE
    return EXIT_OK
