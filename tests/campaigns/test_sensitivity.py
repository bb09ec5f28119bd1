"""Sensitivity campaigns (campaigns.sensitivity): the file, SALib's estimators through the
campaign's plan and report on functions with known indices, and a small Morris study
through the FMUs on Dask, the same on 1 and 2 workers and after an interruption."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import campaigns as cmp
from campaigns import report as report
from campaigns import sensitivity as sens
from campaigns import sensitivity_report
from study.scenario import ScenarioError

from helpers import campaign_cli, campaign_refused, write_campaign

MORRIS = """\
name = "{name}"
description = "Morris screening of 3 parameters, 16 runs of 5 s"
scenario = "paper_square_wave"
stop_time = 5.0
trajectory_interval = 0.5

[sensitivity]
method = "morris"
seed = 7
trajectories = 4
levels = 4
outputs = ["max_abs_alpha_rad", "max_abs_altitude_error_ft"]

[[sensitivity.parameters]]
target = "plant.ce"
half_width = 0.03

[[sensitivity.parameters]]
target = "plant.rho0"
half_width = 0.06

[[sensitivity.parameters]]
target = "vehicle.m"
half_width = 0.03
apply_to = "both"
"""

# The same study as Sobol indices: N = 4, 4 x (3 + 2) = 20 runs.
SOBOL = (MORRIS.replace("Morris screening of 3 parameters, 16 runs", "Sobol indices of 3 parameters, 20 runs")
         .replace('method = "morris"\nseed = 7\ntrajectories = 4\nlevels = 4',
                  'method = "sobol"\nseed = 7\nsamples = 4'))
RUNS = {"morris": 16, "sobol": 20}

# The Ishigami function's inputs are uniform on [-pi, pi]: absolute offsets of three
# plant parameters whose declared ranges hold nominal +- pi (the stand-in run reads
# the offsets back as value - nominal).
ISHIGAMI = """\
name = "{name}"
description = "Ishigami function through the plan, a stand-in for the run"
scenario = "paper_square_wave"
stop_time = 5.0

[sensitivity]
method = "sobol"
seed = 3
samples = 1024
second_order = true
outputs = ["altitude within 160 ft of the filtered command"]

[[sensitivity.parameters]]
target = "plant.m"
kind = "absolute"
half_width = 3.141592653589793

[[sensitivity.parameters]]
target = "plant.Iyy"
kind = "absolute"
half_width = 3.141592653589793

[[sensitivity.parameters]]
target = "plant.S"
kind = "absolute"
half_width = 3.141592653589793
"""
OUTPUT = "altitude within 160 ft of the filtered command"


def stand_in(plan, f):
    """The records of every run of ``plan``, the output ``f(offsets)`` instead of a
    co-simulation (the campaign's run record, as :func:`campaigns.run_one` makes it)."""
    names = [d.target.text for d in plan.campaign.dispersions]
    records = []
    for spec in plan:
        x = np.array([spec.values[n] - plan.nominal[n] for n in names])
        records.append({"run": spec.index, "seed": spec.seed, "status": "completed",
                        "message": "", "time_of_failure": None, "values": dict(spec.values),
                        "criteria": [(OUTPUT, float(f(x)), True)], "metrics": {},
                        "trajectory": None, "wall_s": 0.0})
    return records


def ishigami(x, a=7.0, b=0.1):
    return math.sin(x[0]) + a * math.sin(x[1]) ** 2 + b * x[2] ** 4 * math.sin(x[0])


def ishigami_indices(a=7.0, b=0.1):
    """The closed-form first-order, total and second-order indices (Ishigami and Homma 1990)."""
    v1 = 0.5 * (1 + b * math.pi ** 4 / 5) ** 2
    v2 = a * a / 8
    v13 = 8 * b * b * math.pi ** 8 / 225
    v = v1 + v2 + v13
    return ([v1 / v, v2 / v, 0.0], [(v1 + v13) / v, v2 / v, v13 / v],
            {(0, 1): 0.0, (0, 2): v13 / v, (1, 2): 0.0})


def test_sobol_indices_of_the_ishigami_function_through_the_campaign(tmp_path, infos):
    c = cmp.load_campaign(write_campaign(tmp_path, ISHIGAMI, "ishigami"))
    plan = cmp.plan(c, infos)
    assert len(plan) == 1024 * (2 * 3 + 2)
    records = stand_in(plan, ishigami)
    s = report.write_all(c, records, tmp_path / "out", len(plan), {}, figures=False)
    entry = s["sensitivity"]["outputs"][OUTPUT]
    assert entry["status"] == "computed" and entry["runs_without_value"] == 0
    s1, st, s2 = ishigami_indices()
    names = ["plant.m", "plant.Iyy", "plant.S"]
    for j, n in enumerate(names):
        i = entry["indices"][n]
        # inside twice the 95 % bootstrap interval (7 numbers: one outside 1x is expected)
        assert abs(i["S1"] - s1[j]) <= 2 * i["S1_conf"], (n, i, s1[j])
        assert abs(i["ST"] - st[j]) <= 2 * i["ST_conf"], (n, i, st[j])
        assert i["ST_conf"] < 0.1
    for (a, b), exact in s2.items():
        got = entry["S2"][f"{names[a]} x {names[b]}"]
        assert abs(got["S2"] - exact) <= 2 * got["S2_conf"], (a, b, got, exact)
    assert entry["ranking"] == ["plant.m", "plant.Iyy", "plant.S"]
    # the convergence check: the first half of the design is the design of N / 2
    half = entry["convergence"]
    assert half["samples"] == 512
    c2 = replace(c, text=c.text.replace("samples = 1024", "samples = 512"),
                 sensitivity=replace(c.sensitivity, samples=512), runs=512 * 8)
    small = sens.analyse(c2, records[:512 * 8])["outputs"][OUTPUT]["indices"]
    assert half["indices"] == {n: {k: small[n][k] for k in ("S1", "ST")} for n in names}
    assert half["max_abs_change_ST"] == max(abs(entry["indices"][n]["ST"] - small[n]["ST"])
                                            for n in names)
    text = (tmp_path / "out" / "indices.csv").read_text()
    assert text.splitlines()[0] == "output,status,rank,parameter,S1,S1_conf,ST,ST_conf,reason"
    assert len(text.splitlines()) == 1 + 3


def test_morris_elementary_effects_of_a_linear_function_are_exact(tmp_path, infos):
    """f = sum c_j x_j: every elementary effect over a range of 2 pi is c_j 2 pi, sigma 0."""
    text = (ISHIGAMI.replace('method = "sobol"', 'method = "morris"')
            .replace("samples = 1024\nsecond_order = true\n", "trajectories = 10\n"))
    c = cmp.load_campaign(write_campaign(tmp_path, text, "linear"))
    plan = cmp.plan(c, infos)
    assert len(plan) == 10 * 4
    coefficients = np.array([3.0, -1.0, 0.25])
    records = stand_in(plan, lambda x: coefficients @ x)
    entry = sens.analyse(c, records)["outputs"][OUTPUT]
    assert entry["ranking"] == ["plant.m", "plant.Iyy", "plant.S"]
    for n, coefficient in zip(["plant.m", "plant.Iyy", "plant.S"], coefficients):
        i = entry["indices"][n]
        # exact but for the rounding of value - nominal on parameters of 1e3..1e6
        assert i["mu_star"] == pytest.approx(abs(coefficient) * 2 * math.pi, rel=1e-6)
        assert i["mu"] == pytest.approx(coefficient * 2 * math.pi, rel=1e-6)
        assert i["sigma"] < 1e-6 * abs(coefficient)


def test_an_index_is_refused_when_a_run_has_no_value(tmp_path, infos):
    text = ISHIGAMI.replace("samples = 1024", "samples = 8")
    c = cmp.load_campaign(write_campaign(tmp_path, text, "refused"))
    plan = cmp.plan(c, infos)
    records = stand_in(plan, ishigami)
    for i in (3, 17):
        records[i]["status"] = "failed"
    del records[40]
    analysis = sens.analyse(c, records)
    entry = analysis["outputs"][OUTPUT]
    assert entry["status"] == "refused" and "indices" not in entry
    assert entry["runs_without_value"] == 3 and entry["runs_without_value_ids"] == [3, 17, 40]
    assert "2 runs did not complete" in entry["reason"] and "1 runs were not run" in entry["reason"]
    assert analysis["failed_runs"] == 2 and analysis["missing_runs"] == 1
    assert "refused" in "\n".join(sensitivity_report.ranking_lines(analysis))
    # an output with one value in every run has no variance to attribute
    constant = sens.analyse(c, stand_in(plan, lambda x: 1.0))["outputs"][OUTPUT]
    assert constant["status"] == "refused" and "no variance" in constant["reason"]


def test_the_design_of_2n_starts_with_the_design_of_n(tmp_path):
    """The convergence check at N and 2N reads the first half of the 2N campaign."""
    c = cmp.load_campaign(write_campaign(tmp_path, ISHIGAMI, "ishigami"))
    small = sens.design(c.sensitivity, c.dispersions)
    big = sens.design(replace(c.sensitivity, samples=2048), c.dispersions)
    assert np.array_equal(big[:len(small)], small)


BAD = [
    ('method = "morris"', 'method = "fast"', "sensitivity.method"),
    ("seed = 7", "seed = -1", "sensitivity.seed"),
    ("seed = 7", "seed = 1.5", "sensitivity.seed"),
    ("seed = 7\n", "", "sensitivity.seed"),
    ("trajectories = 4", "trajectories = 1", "sensitivity.trajectories"),
    ("trajectories = 4\n", "", "sensitivity.trajectories"),
    ("levels = 4", "levels = 5", "sensitivity.levels"),
    ("levels = 4", "levels = 4\nsamples = 64", "sensitivity.samples"),
    ("levels = 4", "levels = 4\nsecond_order = true", "sensitivity.second_order"),
    ('method = "morris"', 'method = "sobol"', "sensitivity.trajectories"),
    ('method = "morris"\nseed = 7\ntrajectories = 4\nlevels = 4',
     'method = "sobol"\nseed = 7\nsamples = 100', "sensitivity.samples"),
    ('method = "morris"\nseed = 7\ntrajectories = 4\nlevels = 4',
     'method = "sobol"\nseed = 7\nsamples = 64\nsecond_order = 1', "sensitivity.second_order"),
    ('method = "morris"\nseed = 7\ntrajectories = 4\nlevels = 4',
     'method = "sobol"\nseed = 7\nsamples = 262144', "sensitivity.samples"),
    ("trajectories = 4", "trajectories = 300000", "sensitivity.trajectories"),
    ('outputs = ["max_abs_alpha_rad", "max_abs_altitude_error_ft"]', 'outputs = []',
     "sensitivity.outputs"),
    ('outputs = ["max_abs_alpha_rad", "max_abs_altitude_error_ft"]',
     'outputs = ["max_abs_alpha_rad", "max_abs_alpha_rad"]', "sensitivity.outputs"),
    ('outputs = ["max_abs_alpha_rad", "max_abs_altitude_error_ft"]',
     'outputs = ["altitude within 5 ft"]', "sensitivity.outputs"),
    ('outputs = ["max_abs_alpha_rad", "max_abs_altitude_error_ft"]', 'outputs = "alpha"',
     "sensitivity.outputs"),
    ("levels = 4", "levels = 4\nruns = 10", "sensitivity.runs"),
    ('target = "plant.ce"', 'target = "plant"', "sensitivity.parameters[0].target"),
    ('target = "plant.ce"', 'target = "step.outer"', "sensitivity.parameters[0].target"),
    ('target = "plant.ce"', 'target = "plant.rho0"', "sensitivity.parameters[1]"),
    ("half_width = 0.03\n", "", "sensitivity.parameters[0].half_width"),
    ("half_width = 0.03", "half_width = 0.0", "sensitivity.parameters[0].half_width"),
    ("half_width = 0.03", "half_width = 1.0", "sensitivity.parameters[0].half_width"),
    ("half_width = 0.03", "half_width = 0.03\nkind = \"percent\"",
     "sensitivity.parameters[0].kind"),
    ("half_width = 0.03", "half_width = 0.03\ndistribution = \"normal\"",
     "sensitivity.parameters[0].distribution"),
    ("half_width = 0.03", "half_width = 0.03\napply_to = \"both\"",
     "sensitivity.parameters[0].apply_to"),
    ('apply_to = "both"', 'apply_to = "pilot"', "sensitivity.parameters[2].apply_to"),
    ('[[sensitivity.parameters]]\ntarget = "plant.rho0"\nhalf_width = 0.06\n\n'
     '[[sensitivity.parameters]]\ntarget = "vehicle.m"\nhalf_width = 0.03\napply_to = "both"\n',
     "", "sensitivity.parameters"),
    ("[sensitivity]", "[monte_carlo]\nruns = 2\nseed = 1\n[sensitivity]", "monte_carlo"),
]


@pytest.mark.parametrize("old,new,key", BAD, ids=[f"{b[2]}:{b[1].strip()[:24]}" for b in BAD])
def test_malformed_sensitivity_section_refused_naming_the_key(tmp_path, old, new, key):
    campaign_refused(tmp_path, MORRIS.format(name="small"), old, new, key)


def test_outputs_and_ranges_checked_against_the_fmus(tmp_path, infos):
    text = MORRIS.format(name="small")
    path = tmp_path / "small.toml"
    path.write_text(text.replace('"max_abs_alpha_rad"', '"max_abs_alfa_rad"'))
    c = cmp.load_campaign(path)   # a metric's name is only checked against the FMUs
    with pytest.raises(ScenarioError) as info:
        cmp.plan(c, infos)
    assert info.value.key == "sensitivity.outputs" and "max_abs_alpha_rad" in str(info.value)
    path.write_text(text.replace('target = "plant.ce"', 'target = "plant.nothing"'))
    with pytest.raises(ScenarioError) as info:
        cmp.plan(cmp.load_campaign(path), infos)
    assert info.value.key == "sensitivity.parameters[0].target"
    with pytest.raises(ScenarioError) as info:
        cmp.plan(cmp.load_campaign(write_campaign(tmp_path, MORRIS, "small")), infos, runs=3)
    assert info.value.key == "sensitivity"
    # a criterion --direct cannot evaluate (it records no elevator flag)
    name = "elevator command on a limit at most 1 % of the time"
    path.write_text(text.replace('"max_abs_alpha_rad", ', f'"{name}", '))
    c = cmp.for_direct_loop(cmp.load_campaign(path))
    with pytest.raises(ScenarioError) as info:
        cmp.plan(c, infos)
    assert info.value.key == "sensitivity.outputs" and "not recorded by --direct" in str(info.value)


def test_shipped_sensitivity_campaigns(infos):
    mc = cmp.load_campaign("xu_uncertainty")
    for name in ("xu_morris", "xu_sobol"):
        c = cmp.load_campaign(name)
        assert c.kind == "sensitivity"
        # the same six uncertainties over the same ranges as the Monte Carlo
        assert [(d.target.text, d.kind, d.half_width) for d in c.dispersions] == \
            [(d.target.text, d.kind, d.half_width) for d in mc.dispersions]
        assert len(cmp.plan(c, infos)) == c.runs


# ---------------------------------------------------------------------------
# Through the FMUs, on Dask


@pytest.fixture(scope="module", params=("morris", "sobol"))
def sensitivity_studies(request, tmp_path_factory, built_fmus):
    """A small study through the FMUs on 2 workers: ``(folder, file, method)``."""
    method = request.param
    folder = tmp_path_factory.mktemp("sensitivity")
    path = write_campaign(folder, MORRIS if method == "morris" else SOBOL, method)
    assert campaign_cli(path, "--workers", 2, "--results", folder / "two") == 0
    return folder, path, method


def _indices(folder: Path) -> tuple[dict, str]:
    s = json.loads((folder / "summary.json").read_text())
    return s["sensitivity"], (folder / "indices.csv").read_text()


def test_morris_campaign_through_the_fmus(sensitivity_studies, capsys):
    folder, _, method = sensitivity_studies
    if method != "morris":
        pytest.skip("the Morris study's own figures")
    analysis, text = _indices(folder / "two" / "morris")
    assert analysis["runs"] == 16 and analysis["failed_runs"] == 0
    for name in ("max_abs_alpha_rad", "max_abs_altitude_error_ft"):
        entry = analysis["outputs"][name]
        assert entry["status"] == "computed", entry
        assert sorted(entry["ranking"]) == ["plant.ce", "plant.rho0", "vehicle.m"]
        assert all(entry["indices"][p]["mu_star"] > 0 for p in entry["ranking"])
    # the density drives the altitude error, the elevator effectiveness the alpha peak
    assert analysis["outputs"]["max_abs_altitude_error_ft"]["ranking"][0] == "plant.rho0"
    assert analysis["outputs"]["max_abs_alpha_rad"]["ranking"][-1] == "plant.rho0"
    assert len(text.splitlines()) == 1 + 2 * 3
    for k in (1, 2):
        assert (folder / "two" / "morris" / f"figure_indices_{k}.png").stat().st_size > 10_000
    assert (folder / "two" / "morris" / "figure_envelope.png").exists()


def test_sobol_campaign_through_the_fmus(sensitivity_studies):
    folder, _, method = sensitivity_studies
    if method != "sobol":
        pytest.skip("the Sobol study's own figures")
    analysis, text = _indices(folder / "two" / "sobol")
    assert analysis["runs"] == 20 and analysis["failed_runs"] == 0
    for name in ("max_abs_alpha_rad", "max_abs_altitude_error_ft"):
        entry = analysis["outputs"][name]
        assert entry["status"] == "computed", entry
        assert sorted(entry["ranking"]) == ["plant.ce", "plant.rho0", "vehicle.m"]
        assert all(math.isfinite(entry["indices"][p][k]) for p in entry["ranking"]
                   for k in ("S1", "ST", "S1_conf", "ST_conf"))
    assert len(text.splitlines()) == 1 + 2 * 3


def test_indices_identical_on_one_worker_and_after_resume(sensitivity_studies, tmp_path, monkeypatch,
                                                          capsys):
    """Morris and Sobol: the indices, value for value, on 1 worker and on 2, and
    after Ctrl-C at 7 runs and ``--resume``."""
    from tooling import campaign as driver

    folder, path, method = sensitivity_studies
    expected = _indices(folder / "two" / method)
    assert campaign_cli(path, "--workers", 1, "--results", tmp_path / "one", "--no-figures") == 0
    assert _indices(tmp_path / "one" / method) == expected

    update = driver.Progress.update

    def interrupt(self, record=None, force=False):
        update(self, record, force)
        if record is not None and self.done == 7:
            raise KeyboardInterrupt

    monkeypatch.setattr(driver.Progress, "update", interrupt)
    assert campaign_cli(path, "--workers", 2, "--results", tmp_path, "--no-figures") == 130
    analysis, _ = _indices(tmp_path / method)
    entry = analysis["outputs"]["max_abs_alpha_rad"]
    assert entry["status"] == "refused" and analysis["missing_runs"] == RUNS[method] - 7
    out = capsys.readouterr().out
    assert "refused: " in out and "not run" in out
    monkeypatch.setattr(driver.Progress, "update", update)
    assert campaign_cli(path, "--workers", 2, "--results", tmp_path, "--no-figures", "--resume") == 0
    assert _indices(tmp_path / method) == expected
    out = capsys.readouterr().out
    assert "max_abs_altitude_error_ft:" in out and "1. plant.rho0" in out
