"""Longitudinal dynamics of the generic hypersonic vehicle (NASA Langley): one namespace.

Pure functions of the paper's Section 2, eqs. (1)-(5), and of the engine's
second-order throttle dynamics, eq. (21).  Units are those of the paper:
feet, seconds, radians, slugs.  This module re-exports, under one name
(``from plant import model; model.rates``), the modules that define them:

=========================  ===================================================
:mod:`plant.state`         state and input layout, nominals, validity envelope
:mod:`plant.parameters`    coefficient fits, :data:`PARAMETER_INFO`,
                           :class:`VehicleParameters`
:mod:`plant.equations`     atmosphere, coefficients, forces, :func:`rates`
                           (eqs. (1)-(5), (21))
:mod:`plant.linearization` the analytic Jacobians, :data:`RATE_DEPENDENCIES`
:mod:`plant.integration`   actuator limits, RK4, :func:`integrate`, the model
                           shape (``Inputs``, ``Outputs``, ``update``: doStep)
:mod:`plant.trim`          :func:`trim`, :func:`cruise_trim`, :func:`solve_3x3`
=========================  ===================================================

State vector ``x`` (index constants :data:`V` ... :data:`BETA_DOT`)::

    x = [V, h, gamma, alpha, q, beta, beta_dot]
         ft/s ft rad  rad  rad/s  1   1/s

Input vector ``u``::

    u = [delta_e, beta_c]
         rad      1

The aerodynamic and thrust coefficients are exactly those printed in the paper
(angles in radians).  The sign of the ``alpha**2`` term of ``C_M(alpha)`` is a
parameter, ``cm_alpha2``: the paper prints ``+0.035``; Wang and Stengel (2000)
and most later papers use ``-0.035``.  Eq. (1) as printed divides
``T cos alpha - D`` by ``m V``, which is not an acceleration; the default is
the dimensionally consistent ``/ m`` and ``eq1_as_printed`` keeps the printed
form reachable.  See ``docs/plant.md``.

Everything is scalar Python arithmetic on floats (``math``), because the
FMU calls it thousands of times per simulated second, and because what runs
inside an FMU imports only the standard library and what the FMU carries: the
trim's linear solve is :func:`solve_3x3`, not ``numpy.linalg``.  numpy is
imported only inside the array API that tests, docs and the master use
(:func:`derivatives`, :func:`jacobian`, :func:`rk4_step`), which wraps the
scalar functions (one definition of each equation).  The hot path is
annotated precisely (``float``, the 7-float :data:`State` tuple, ``Final``
constants): mypyc compiles these modules for the FMUs (``tooling/compiled.py``,
``docs/compiled-runtime.md``) into C on unboxed doubles, with the same
operations in the same order, so the results are bit-identical.  Compiled,
a function annotated ``float`` accepts ``int`` and ``float`` (NumPy's
``float64`` too), not arrays.
"""

from __future__ import annotations

from plant.state import (ALPHA, ALPHA_MAX, as_state, BETA, BETA_C, BETA_DOT, DELTA_E, GAMMA,
                         GAMMA_MAX, H, H_MIN, INPUT_NAMES, INPUT_UNITS, is_valid, Q, State,
                         state_is_valid, STATE_NAMES, STATE_NOMINALS, STATE_UNITS, V, V_MIN,
                         validity_violation)  # noqa: F401
from plant.parameters import (ATMOSPHERES, CD_0, CD_ALPHA, CD_ALPHA2, check_parameters, CL_ALPHA,
                              CM_0, CM_ALPHA, CM_ALPHA2_LITERATURE, CM_ALPHA2_PAPER, CMQ_0,
                              CMQ_ALPHA, CMQ_ALPHA2, CRUISE_H, CRUISE_V, CT_HIGH_OFFSET,
                              CT_HIGH_SLOPE, CT_LOW_SLOPE, Parameter, PARAMETER_INFO, POSITIVE,
                              VehicleParameters)  # noqa: F401
from plant.equations import (air_density, air_density_slope, derivatives, drag_coefficient,
                             FORCE_NAMES, Forces, forces, lift_coefficient, moment_coefficient,
                             moment_coefficient_alpha, pitch_damping_polynomial, rates,
                             thrust_coefficient, thrust_coefficient_affine)  # noqa: F401
from plant.linearization import (forces_linearization, jacobian, linearization, RATE_DEPENDENCIES,
                                 Rows)  # noqa: F401
from plant.integration import (apply_actuator_limits, Feedthrough, feedthrough, Inputs,
                               integrate, Outputs, rk4_step, rk4_step_scalar, sample,
                               StepSettings, substeps, update)  # noqa: F401
from plant.trim import (cruise_trim, fma, solve_3x3, Trim, trim)  # noqa: F401
