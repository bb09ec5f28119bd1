"""Measure the inner loop study (docs/inner-loop-study.md): figures and tables.

    python build.py figures

writes ``docs/figures/inner_loop_*.png`` and prints the study's tables
(markdown) on stdout.  Everything is computed here from the project's pure
functions (no number is typed in): the regular form, T-S model and SMC of
``controllers/``, the plant of ``plant/model.py`` and, for the paper's
scenario, the command generator (``controllers/command.py``) and outer loop
(``controllers/outer_loop.py``) -- sampled as in the study's co-simulation:
command and outer loop every 0.05 s (the study's step; the shipped scenarios
now use 0.02 s), inner loop and plant every 0.01 s, the inner loop
extrapolating the outer loop's sample.  About half a minute of wall time.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from controllers import command, inner_loop, outer_loop, regular_form, smc, ts_fuzzy  # noqa: E402
from controllers.inner_loop import PAPER_GAINS, InnerLoopParameters  # noqa: E402
from controllers.smc import SlidingModeGains  # noqa: E402
from controllers.ts_fuzzy import Membership  # noqa: E402
from plant import model  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ROOT / "docs" / "figures"
VP = model.VehicleParameters()
TRIM = model.trim(model.CRUISE_V, model.CRUISE_H, VP)
FM = regular_form.fast_model(model.CRUISE_V, model.CRUISE_H, VP)
DT, DT_OUTER = 0.01, 0.05
SHIPPED = InnerLoopParameters()


def table(header, rows):
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for row in rows:
        print("| " + " | ".join(str(c) for c in row) + " |")
    print()


def g(x, digits=3):
    return f"{x:.{digits}g}"


# ---------------------------------------------------------------------------- constants


def constants_table():
    print(f"### Constants of the regular form at the cruise point ({model.CRUISE_V:.0f} ft/s, "
          f"{model.CRUISE_H:,.0f} ft)\n")
    gains = SlidingModeGains()
    norm_c = gains.norm_c
    cb = gains.c3 * FM.b
    table(["quantity", "value", "unit"], [
        ["K_L = qbar S C_L_alpha / (m V)", g(FM.k_lift, 4), "1/s"],
        ["G = (mu - V^2 r) / (V r^2)", g(FM.gravity, 4), "rad/s"],
        ["K_M = qbar S cbar / Iyy", g(FM.k_moment, 4), "1/s^2"],
        ["b = K_L K_M ce", g(FM.b, 4), "1/s^3"],
        ["CB = c3 b (C = [0.5, 0.5, 1])", g(cb, 4), "1/s^3"],
        ["norm of C", g(norm_c, 4), "-"],
        ["1/(norm([CB]^-1) norm(C)) = upper bound of k", g(cb / norm_c, 4), "1/s^3"],
        ["elevator authority over e3_dot, CB * 20 deg", g(cb * VP.delta_e_max, 4), "rad/s^3"],
        ["trim elevator / its share of CB*u, b * delta_e_trim", g(FM.b * TRIM.delta_e, 4), "rad/s^3"],
    ])
    thrust = 0.5 * VP.rho0 * model.CRUISE_V ** 2 * VP.S * model.thrust_coefficient(TRIM.beta)
    lift_term = 0.5 * VP.rho0 * model.CRUISE_V ** 2 * VP.S * model.lift_coefficient(TRIM.alpha) / (VP.m * model.CRUISE_V)
    print(f"Neglected thrust term of gamma_dot at trim: T sin(alpha)/(m V) = "
          f"{thrust * math.sin(TRIM.alpha) / (VP.m * model.CRUISE_V):.3g} rad/s, against "
          f"L/(m V) = {lift_term:.3g} rad/s.\n")


def condition_table():
    print("### The paper's condition rho2 <= k <= 1/(||[CB]^-1|| ||C||) and eta2\n")
    e = (0.0, 0.0, 0.0)
    ts = ts_fuzzy.ts_model(FM, e, (0.0, 0.0, 0.0), SHIPPED.memberships)
    rows = []
    for name, gains in (("paper (eta1 = 1, k = 0.5, rho = 2, 2, 0.5)", PAPER_GAINS),
                        ("shipped", SlidingModeGains())):
        for policy in (smc.POLICY_ZERO, smc.POLICY_PRINTED):
            gg = replace(gains, policy=policy, boundary_layer=False)
            c = smc.sliding_mode_control(gg, ts, (1e-6, 0.0, 0.0))
            gain = gg.eta1 + c.eta2 + gg.norm_c * gg.rho_0
            rows.append([name, smc.POLICY_NAMES[policy], g(c.kappa), "yes" if c.condition_holds else "no",
                         g(c.eta2), g(gain), g(gain / (gg.c3 * FM.b))])
            if c.condition_holds:
                break          # both policies agree when the condition holds
    table(["constants", "eta2 policy", "kappa = k norm([CB]^-1) norm(C)", "condition holds",
           "eta2 at e = 0 [rad/s^3]", "switching gain eta1 + eta2 + norm(C) rho0 [rad/s^3]",
           "abs(u_s) = gain / CB [rad]"], rows)


# ---------------------------------------------------------------------------- T-S model


def box_error(memberships, y_fd=(0.0, 0.0, 0.0), n=11, half=0.01):
    grid = np.linspace(-half, half, n)
    errs = [ts_fuzzy.ts_model(FM, e, y_fd, memberships).drift(e) - regular_form.drift(FM, e, y_fd)
            for e in itertools.product(grid, grid, grid)]
    return np.array(errs)


def membership_table(closed_loop):
    print("### Membership sharpness (crossings at +-grid/2 in every case)\n")
    rows = []
    for sharpness in (0.5, 1.0, 2.0, 4.0):
        m = (Membership.even(0.01, sharpness),) * 3
        errs = box_error(m)
        ts0 = ts_fuzzy.ts_model(FM, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), m)
        bias = ts0.drift((0.0, 0.0, 0.0)) - regular_form.drift(FM, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        w = ts_fuzzy.normalized_grades(0.0, m[0])
        run = closed_loop(InnerLoopParameters(memberships=m))
        rows.append([g(sharpness), g(m[0].zeta_bar, 5), g(w[1], 4), g(np.abs(errs).max()),
                     g(np.sqrt((errs ** 2).mean())), g(bias), *run_cells(run)[0:3:2]])
    table(["sharpness", "zeta_bar [1/unit]", "own weight at e = 0", "max abs(a_TS - a) over box",
           "rms over box", "bias at e = 0", "paper scenario: rms e1 [rad]",
           "max abs(h - h_d) [ft]"], rows)


def outside_table():
    print("### T-S model error outside the box (3000 random e per shell, shipped memberships)\n")
    rng = np.random.default_rng(0)
    rows = []
    for half in (0.01, 0.02, 0.05, 0.2):
        worst_valid, norm_at_worst = 0.0, 0.0
        worst_all = 0.0
        for y_fd in ((0.0, 0.0, 0.0), (0.05, 0.01, 0.002), (-0.05, -0.01, -0.002)):
            for _ in range(1000):
                e = rng.uniform(-half, half, 3)
                err = abs(ts_fuzzy.ts_model(FM, e, y_fd, SHIPPED.memberships).drift(e)
                          - regular_form.drift(FM, e, y_fd))
                gamma, alpha, _ = regular_form.states(FM, e, y_fd)
                worst_all = max(worst_all, err)
                if abs(alpha) <= model.ALPHA_MAX and abs(gamma) <= model.GAMMA_MAX and err > worst_valid:
                    worst_valid, norm_at_worst = err, float(np.linalg.norm(e))
        rows.append([g(half), g(worst_all), g(worst_valid), g(norm_at_worst),
                     g(SHIPPED.gains.rho_0 + SHIPPED.gains.rho_1 * norm_at_worst)])
    table(["max abs(e_j)", "max error, all", "max error, alpha and gamma valid",
           "norm(e) there", "rho0 + rho1 norm(e) (shipped)"], rows)


def figure_memberships():
    z = np.linspace(-0.025, 0.025, 1001)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, sharpness, title in ((axes[0], 1.0, "sharpness 1 (slopes matched at crossings)"),
                                 (axes[1], 2.0, "sharpness 2 (shipped)")):
        m = Membership.even(0.01, sharpness)
        raw = np.array([ts_fuzzy.grades(v, m) for v in z])
        norm = np.array([ts_fuzzy.normalized_grades(v, m) for v in z])
        for j, (label, color) in enumerate((("F1 (sigmoid, -0.01)", "C0"), ("F2 (Gaussian, 0)", "C1"),
                                            ("F3 (sigmoid, +0.01)", "C2"))):
            ax.plot(z, raw[:, j], color=color, ls="--", lw=1)
            ax.plot(z, norm[:, j], color=color, lw=1.8, label=label)
        for p in (-0.01, 0.0, 0.01):
            ax.axvline(p, color="0.6", lw=0.6)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("e_j (the paper's box is [-0.01, 0.01])")
    axes[0].set_ylabel("grade (dashed raw, solid normalized)")
    axes[1].legend(fontsize=8, loc="center right")
    fig.tight_layout()
    fig.savefig(FIGURES / "inner_loop_memberships.png", dpi=110)
    plt.close(fig)


def figure_model_error():
    n = 81
    e2 = np.linspace(-0.012, 0.012, n)
    e3 = np.linspace(-0.012, 0.012, n)
    err = np.zeros((n, n))
    for i, a in enumerate(e3):
        for j, b in enumerate(e2):
            e = (0.0, b, a)
            err[i, j] = (ts_fuzzy.ts_model(FM, e, (0.0, 0.0, 0.0), SHIPPED.memberships).drift(e)
                         - regular_form.drift(FM, e, (0.0, 0.0, 0.0)))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    im = axes[0].pcolormesh(e2, e3, err * 1e3, cmap="RdBu_r", shading="auto",
                            vmin=-3, vmax=3)
    fig.colorbar(im, ax=axes[0], label="a_TS - a [1e-3 rad/s^3]")
    for p in itertools.product((-0.01, 0.0, 0.01), repeat=2):
        axes[0].plot(*p, "k+", ms=6)
    axes[0].set_xlabel("e2 [rad/s]")
    axes[0].set_ylabel("e3 [rad/s^2]")
    axes[0].set_title("T-S model error at e1 = 0 (shipped memberships)", fontsize=10)
    line = np.linspace(-0.02, 0.02, 401)
    exact = [regular_form.drift(FM, (0.0, v, 0.0), (0.0, 0.0, 0.0)) for v in line]
    axes[1].plot(line, exact, "k", lw=2, label="nonlinear a(e), eq. (12)")
    for sharpness, style in ((1.0, "--"), (2.0, "-")):
        m = (Membership.even(0.01, sharpness),) * 3
        axes[1].plot(line, [ts_fuzzy.ts_model(FM, (0.0, v, 0.0), (0.0, 0.0, 0.0), m).drift((0.0, v, 0.0))
                            for v in line], style, lw=1.2, label=f"T-S model, sharpness {sharpness:g}")
    for p in (-0.01, 0.0, 0.01):
        axes[1].axvline(p, color="0.6", lw=0.6)
    axes[1].set_xlabel("e2 [rad/s] (e1 = e3 = 0); alpha = trim + e2 / K_L")
    axes[1].set_ylabel("a [rad/s^3]")
    axes[1].legend(fontsize=8)
    axes[1].set_title("along e2: the rules are tangents at -0.01, 0, 0.01", fontsize=10)
    fig.tight_layout()
    fig.savefig(FIGURES / "inner_loop_model_error.png", dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------- closed loops


def paper_scenario(params, seconds=200.0, estimate=False):
    """Command -> outer loop (0.05 s) -> inner loop -> plant (0.01 s), pure functions.

    Returns a dict of arrays, or the error message if the run stopped.
    """
    cp = command.CommandParameters()
    cs = command.initial_state(0.0, cp)
    og = outer_loop.OuterLoopGains()
    integ = outer_loop.Integrators()
    x = TRIM.state
    est = inner_loop.CommandRateEstimator()
    ratio = round(DT_OUTER / DT)
    cols = {k: [] for k in ("t", "h", "h_d", "gamma", "gamma_d", "gamma_d_dot", "alpha", "e1", "s",
                            "delta_e", "limited")}
    try:
        for k in range(round(seconds / DT)):
            t = k * DT
            if k % ratio == 0:
                co = command.outputs(cs, t, cp)
                ref = outer_loop.Reference(co.h_d, co.h_d_dot, co.h_d_ddot, co.h_d_dddot,
                                           co.V_d, co.V_d_dot)
                oo = outer_loop.evaluate(outer_loop.Measurement(*x[:5]), ref, integ, og, VP)
                integ = outer_loop.advance_integrators(integ, oo, DT_OUTER)
                cs = command.advance(cs, t, DT_OUTER, cp)
                tc, h_d = t, co.h_d
            jerk = est.update(tc, oo.gamma_d_ddot) if estimate else 0.0
            out = inner_loop.inner_loop_control(t, *x[:5], oo.gamma_d, oo.gamma_d_dot,
                                                oo.gamma_d_ddot, tc, params, jerk)
            for key, value in (("t", t), ("h", x[1]), ("h_d", h_d), ("gamma", x[2]),
                               ("gamma_d", out.command[0]), ("gamma_d_dot", out.command[1]),
                               ("alpha", x[3]), ("e1", out.e[0]),
                               ("s", out.s),
                               ("delta_e", out.delta_e), ("limited", out.elevator_limited)):
                cols[key].append(value)
            u, _, _ = model.apply_actuator_limits((out.delta_e, oo.beta_c), VP)
            x = model.integrate(x, u, DT, 0.01, VP)
    except ValueError as exc:
        return f"stopped at t = {t:.2f} s: {str(exc).split(': ', 1)[-1][:70]}"
    return {k: np.array(v, dtype=float) for k, v in cols.items()}


def run_cells(run):
    """rms e1, max |e1|, max |h - h_d|, max alpha, elevator total variation per s, time at a limit."""
    if isinstance(run, str):
        return ["-", "-", "-", "-", "-", "-", run]
    e1, de = run["e1"], run["delta_e"]
    duration = run["t"][-1] - run["t"][0]
    return [g(np.sqrt(np.mean(e1 ** 2))), g(np.abs(e1).max()), g(np.abs(run["h"] - run["h_d"]).max(), 4),
            g(math.degrees(np.abs(run["alpha"]).max())), g(np.abs(np.diff(de)).sum() / duration), f"{100 * run['limited'].mean():.1f} %",
            "completed"]


def switching_runs():
    variants = [
        ("paper constants, printed sign, eta2 = 0 (policy 0)", InnerLoopParameters(gains=PAPER_GAINS), False),
        ("paper constants, printed sign, eta2 as printed (policy 1)",
         InnerLoopParameters(gains=replace(PAPER_GAINS, policy=smc.POLICY_PRINTED)), False),
        ("paper constants, sat(s/phi), phi = 1e-3",
         InnerLoopParameters(gains=replace(PAPER_GAINS, boundary_layer=True, phi=1e-3)), False),
        ("shipped constants, printed sign", InnerLoopParameters(gains=SlidingModeGains(boundary_layer=False)), False),
    ]
    for phi in (1e-4, 3e-4, 1e-3, 3e-3, 1e-2):
        label = f"shipped constants, sat(s/phi), phi = {phi:g}" + (" (shipped)" if phi == 1e-3 else "")
        variants.append((label, InnerLoopParameters(gains=SlidingModeGains(phi=phi)), False))
    variants.append(("shipped, gamma_d''' estimated from samples", SHIPPED, True))
    runs = {}
    rows = []
    for label, params, estimate in variants:
        run = paper_scenario(params, estimate=estimate)
        runs[label] = run
        rows.append([label, *run_cells(run)])
    print("### The paper's scenario, 200 s (square wave 110,000 <-> 112,000 ft, period 100 s)\n")
    table(["inner loop", "rms e1 [rad]", "max abs(e1) [rad]", "max abs(h - h_d) [ft]",
           "max abs(alpha) [deg]", "elevator activity sum(abs(d delta_e))/T [rad/s]",
           "elevator at a limit", "run"], rows)
    shipped = runs["shipped constants, sat(s/phi), phi = 0.001 (shipped)"]
    peak = np.abs(shipped["gamma_d_dot"]).max()
    print(f"The command itself needs the angle of attack: max |gamma_d_dot| = {peak:.4g} rad/s, "
          f"and gamma_dot = K_L alpha - G cos(gamma) makes that alpha = "
          f"{math.degrees((peak + FM.gravity) / FM.k_lift):.3g} deg.\n")
    return runs


def figure_switching(runs):
    shown = [("paper constants, printed sign, eta2 = 0 (policy 0)", "C3", "paper constants, sign"),
             ("shipped constants, printed sign", "C1", "shipped, sign"),
             ("shipped constants, sat(s/phi), phi = 0.001 (shipped)", "C0", "shipped, sat(s/phi)")]
    window = (48.0, 66.0)
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    base = runs[shown[2][0]]
    sel = (base["t"] >= window[0]) & (base["t"] <= window[1])
    axes[0].plot(base["t"][sel], np.degrees(base["gamma_d"][sel]), "k--", lw=1.5, label="gamma_d (shipped run)")
    for label, color, short in shown:
        run = runs[label]
        sel = (run["t"] >= window[0]) & (run["t"] <= window[1])
        axes[0].plot(run["t"][sel], np.degrees(run["gamma"][sel]), color=color, lw=1, label=f"gamma, {short}")
        axes[1].plot(run["t"][sel], np.degrees(run["e1"][sel]), color=color, lw=1, label=short)
    axes[0].set_ylabel("gamma [deg]")
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("e1 = gamma - gamma_d [deg]")
    axes[1].legend(fontsize=8)
    for ax, (label, color, short) in zip(axes[2:], (shown[2], shown[1])):
        run = runs[label]
        sel = (run["t"] >= window[0]) & (run["t"] <= window[1])
        ax.plot(run["t"][sel], np.degrees(run["delta_e"][sel]), color=color, lw=0.8, label=short)
        ax.set_ylabel("delta_e [deg]")
        ax.legend(fontsize=8, loc="upper right")
    paper = runs[shown[0][0]]
    sel = (paper["t"] >= window[0]) & (paper["t"] <= window[1])
    axes[3].plot(paper["t"][sel], np.degrees(paper["delta_e"][sel]), color="C3", lw=0.3, alpha=0.5,
                 label="paper constants, sign (bang-bang, +-20 deg every step)")
    axes[3].legend(fontsize=8, loc="upper right")
    axes[3].set_xlabel("t [s] (the altitude command rises at t = 50 s)")
    fig.suptitle("Printed switching against the boundary layer, paper's scenario", fontsize=11)
    fig.tight_layout()
    fig.savefig(FIGURES / "inner_loop_switching.png", dpi=110)
    plt.close(fig)


def figure_altitude(runs):
    run = runs["shipped constants, sat(s/phi), phi = 0.001 (shipped)"]
    paper = runs["paper constants, printed sign, eta2 = 0 (policy 0)"]
    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    axes[0].plot(run["t"], run["h_d"], "k--", lw=1.2, label="h_d")
    axes[0].plot(run["t"], run["h"], "C0", lw=1, label="h, shipped inner loop")
    axes[0].plot(paper["t"], paper["h"], "C3", lw=0.8, label="h, paper constants (sign)")
    axes[0].set_ylabel("h [ft]")
    axes[0].legend(fontsize=8)
    axes[1].plot(run["t"], np.degrees(run["gamma_d"]), "k--", lw=1.2, label="gamma_d")
    axes[1].plot(run["t"], np.degrees(run["gamma"]), "C0", lw=1, label="gamma")
    axes[1].set_ylabel("gamma [deg]")
    axes[1].legend(fontsize=8)
    axes[2].plot(run["t"], np.degrees(run["delta_e"]), "C0", lw=0.8)
    axes[2].set_ylabel("delta_e [deg], shipped")
    axes[2].set_xlabel("t [s]")
    fig.suptitle("Paper's scenario (cf. its Fig. 1) with the shipped inner loop", fontsize=11)
    fig.tight_layout()
    fig.savefig(FIGURES / "inner_loop_altitude.png", dpi=110)
    plt.close(fig)


def inner_only(params, x0, seconds, command_fn=None, jerk_fn=None, estimate=False):
    """The inner loop and the plant alone; command samples every 0.05 s (extrapolated)."""
    x = x0
    est = inner_loop.CommandRateEstimator()
    ratio = round(DT_OUTER / DT)
    t_, s_, e1_, de_ = [], [], [], []
    for k in range(round(seconds / DT)):
        t = k * DT
        tc = (k // ratio) * DT_OUTER
        y = command_fn(tc) if command_fn else (0.0, 0.0, 0.0)
        if jerk_fn is not None:
            jerk = jerk_fn(tc)
        else:
            jerk = est.update(tc, y[2]) if estimate else 0.0
        out = inner_loop.inner_loop_control(t, *x[:5], *y, tc, params, jerk)
        t_.append(t)
        s_.append(out.s)
        e1_.append(out.e[0])
        de_.append(out.delta_e)
        x = model.integrate(x, (out.delta_e, TRIM.beta), DT, 0.01, VP)
    return np.array(t_), np.array(s_), np.array(e1_), np.array(de_)


def figure_reaching():
    x0 = list(TRIM.state)
    x0[model.ALPHA] += math.radians(1.0)
    x0[model.Q] += 0.05
    x0 = tuple(x0)
    fig, ax = plt.subplots(figsize=(9, 4))
    for label, gains, color in (("sat(s/phi), phi = 1e-3 (shipped)", SlidingModeGains(), "C0"),
                                ("sat(s/phi), phi = 1e-4", SlidingModeGains(phi=1e-4), "C2"),
                                ("printed sign", SlidingModeGains(boundary_layer=False), "C1")):
        t, s, _, _ = inner_only(InnerLoopParameters(gains=gains), x0, 3.0)
        ax.semilogy(t, np.abs(s), color=color, lw=1, label=f"|s|, {label}")
        if gains.boundary_layer:
            ax.axhline(gains.phi, color=color, ls=":", lw=1)
    ax.set_xlabel("t [s] (from alpha = trim + 1 deg, q = 0.05 rad/s; gamma_d = 0)")
    ax.set_ylabel("|s| [rad/s^2] (dotted: phi)")
    ax.legend(fontsize=8)
    ax.set_title("Reaching the boundary layer: shipped constants", fontsize=10)
    fig.tight_layout()
    fig.savefig(FIGURES / "inner_loop_reaching.png", dpi=110)
    plt.close(fig)


def jerk_table():
    print("### gamma_d''': neglected, estimated from the samples, or exact\n")
    w, amp = 0.5, 0.02

    def smooth(tc):
        return (amp * math.sin(w * tc), amp * w * math.cos(w * tc), -amp * w * w * math.sin(w * tc))

    def smooth_jerk(tc):
        return -amp * w ** 3 * math.cos(w * tc)
    rows = []
    for label, kwargs in (("neglected (shipped)", {}), ("estimated from samples", {"estimate": True}),
                          ("exact (smooth command only)", {"jerk_fn": smooth_jerk})):
        t, s, e1, _ = inner_only(SHIPPED, TRIM.state, 40.0, smooth, **kwargs)
        late = t >= 30.0
        rows.append(["gamma_d = 0.02 sin(0.5 t), inner loop alone", label, g(np.abs(e1[late]).max()),
                     g(np.abs(s[late]).max())])
    for label, estimate in (("neglected (shipped)", False), ("estimated from samples", True)):
        run = paper_scenario(SHIPPED, estimate=estimate)
        cells = run_cells(run)
        rows.append(["paper's scenario, 200 s", label, cells[1],
                     "-" if isinstance(run, str) else g(np.abs(run["s"]).max())])
    table(["command", "gamma_d'''", "max abs(e1) [rad] (smooth: t >= 30 s)", "max abs(s) [rad/s^2]"],
          rows)


def main() -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    constants_table()
    condition_table()
    membership_table(paper_scenario)
    outside_table()
    figure_memberships()
    figure_model_error()
    runs = switching_runs()
    figure_switching(runs)
    figure_altitude(runs)
    figure_reaching()
    jerk_table()
    print("figures: " + ", ".join(sorted(p.name for p in FIGURES.glob("inner_loop_*.png"))))

