"""The multi-rate master on small controllable FMUs (tests/engine/master_fmus/cosim_ticker.py).

Two Ticker instances feed each other their clocks: A (fast) and B (slow).  A
Ticker's outputs change only when it steps, so the recorded values show
exactly when each FMU stepped and which input values it saw.
"""

import numpy as np
import pytest

from cosim.master import ComponentSetup, initialization_order, simulate
from cosim.timing import ConfigurationError, base_step
from study.system import Connection
from helpers import TICKER_LINKS, TICKER_RECORD


def run_pair(ticker, algorithm="gauss-seidel", start=2.0, stop=3.0, slow=0.1, fast=0.01,
             b_params=None, order=("A", "B"), interval=None, a_from_state=True):
    components = [ComponentSetup("A", ticker, fast, {}, a_from_state),
                  ComponentSetup("B", ticker, slow, b_params or {})]
    return simulate(components, TICKER_LINKS, list(order), start, stop, interval or fast,
                    TICKER_RECORD, algorithm=algorithm)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_slow_fmu_steps_once_in_ten_with_its_outputs_held(ticker, algorithm):
    r = run_pair(ticker, algorithm)
    assert r.complete, r.error
    assert r.base_step == pytest.approx(0.01) and r.ratios == {"A": 1, "B": 10}
    assert r.steps == {"A": 100, "B": 10}
    d = r.data
    assert len(d) == 101
    np.testing.assert_allclose(d["time"], 2.0 + 0.01 * np.arange(101), atol=1e-12)
    k = np.arange(101)   # row k: after k base steps
    np.testing.assert_array_equal(d["A.n_steps"], k)
    np.testing.assert_array_equal(d["B.n_steps"], np.ceil(k / 10))   # steps at 0, 10, 20, ...
    np.testing.assert_array_equal(d["B.count"], np.ceil(k / 10))     # Integer outputs too
    # B steps only at multiples of its step, from those communication points
    stepped = d["B.t_last"][1:]
    np.testing.assert_allclose(stepped, 2.0 + 0.1 * np.floor((k[1:] - 1) / 10), atol=1e-12)
    # A sees B's clock held between B's steps: B's last step end before A steps at tick k-1
    seen = d["A.u_seen"][1:]
    expected = 2.0 + 0.1 * np.ceil((k[1:] - 1) / 10)
    np.testing.assert_allclose(seen, expected, atol=1e-12)
    for block in range(10):
        assert len(set(seen[10 * block + 1:10 * block + 10].round(12))) == 1


def test_gauss_seidel_feeds_the_newest_value_jacobi_the_previous(ticker):
    gs, jac = run_pair(ticker, "gauss-seidel"), run_pair(ticker, "jacobi")
    # B steps at ticks j = 0, 10, ...; it sees A's clock after A's step at j
    # (Gauss-Seidel, A comes first) or before it (Jacobi).
    rows = np.arange(1, 101, 10)        # the row right after each of B's steps
    j = rows - 1
    np.testing.assert_allclose(gs.data["B.u_seen"][rows], 2.0 + 0.01 * (j + 1), atol=1e-12)
    np.testing.assert_allclose(jac.data["B.u_seen"][rows], 2.0 + 0.01 * j, atol=1e-12)
    # A is first in the order: it sees the same values either way
    np.testing.assert_array_equal(gs.data["A.u_seen"], jac.data["A.u_seen"])


def test_order_decides_who_sees_new_values(ticker):
    r = run_pair(ticker, "gauss-seidel", order=("B", "A"))
    # B first: at its steps it sees A's clock from before the tick
    rows = np.arange(1, 101, 10)
    np.testing.assert_allclose(r.data["B.u_seen"][rows], 2.0 + 0.01 * (rows - 1), atol=1e-12)
    # A after B: at ticks 10, 20, ... it already sees B's new clock
    assert r.data["A.u_seen"][11] == pytest.approx(2.2)


def test_initialization_gives_valid_upstream_values(ticker):
    r = run_pair(ticker)
    # A first (a loop; its outputs do not depend on its inputs), with the start value of u;
    # B then initializes with A's valid output (its clock = start time), not a zero.
    assert r.init_order == ["A", "B"]
    assert r.data["A.u_seen"][0] == -1.0
    assert r.data["B.u_seen"][0] == 2.0
    assert r.data["A.t_last"][0] == -1.0


def test_initialization_order_follows_the_data_flow(ticker):
    from cosim.instance import model_info
    infos = {n: model_info(ticker) for n in "ABC"}
    links = [Connection("A", "clock", "B", "u"), Connection("B", "clock", "C", "u")]
    assert initialization_order(["C", "B", "A"], links, infos) == (["A", "B", "C"], [])
    # a loop is broken at the FMU whose outputs are its state ...
    loop = links + [Connection("C", "clock", "A", "u")]
    assert initialization_order(["A", "B", "C"], loop, infos, from_state=["B"]) == \
        (["B", "C", "A"], [])
    # ... else at one whose values after initialization (InitialUnknowns) depend
    # on none of its unset inputs: exact, no note (the Ticker's clock is the
    # start time whatever u is)
    assert infos["A"].variables["clock"].initial_dependencies is not None
    assert "u" not in infos["A"].variables["clock"].initial_dependencies
    assert initialization_order(["A", "B", "C"], loop, infos) == (["A", "B", "C"], [])
    # ... else, InitialUnknowns silent, at one whose stepping outputs declare
    # no dependencies, with a note
    import dataclasses
    silent = {n: dataclasses.replace(info, variables={
        k: dataclasses.replace(v, initial_dependencies=None) for k, v in info.variables.items()})
        for n, info in infos.items()}
    order, notes = initialization_order(["A", "B", "C"], loop, silent)
    assert order == ["A", "B", "C"] and "broken at A" in notes[0]


def test_loop_broken_on_initial_dependencies_is_exact(ticker):
    # no FMU flagged as "outputs from state": the Ticker's InitialUnknowns say
    # its clock does not depend on u, so the loop is broken at the first in
    # order, exactly (no note); B then sees no valid value of A yet
    r = run_pair(ticker, a_from_state=False, order=("B", "A"))
    assert r.init_order == ["B", "A"] and r.notes == []
    assert r.data["B.u_seen"][0] == -1.0 and r.data["A.u_seen"][0] == 2.0


def test_output_interval_subsamples(ticker):
    r = run_pair(ticker, interval=0.1)
    assert len(r.data) == 11
    np.testing.assert_array_equal(r.data["A.n_steps"], np.arange(0, 101, 10))


def test_error_mid_run_keeps_partial_results_marked_incomplete(ticker):
    r = run_pair(ticker, b_params={"fail_at": 2.5})
    assert not r.complete
    assert "'B'" in r.error and "fmi2DoStep" in r.error and "t = 2.5 s" in r.error
    assert "fmi2Fatal" in r.error or "fmi2Error" in r.error
    assert "requested failure" in r.error          # the FMU's own logged message
    assert r.data["time"][-1] == pytest.approx(2.5)
    assert len(r.data) == 51
    assert r.steps["B"] == 5


def test_results_written_for_an_incomplete_run(ticker, tmp_path):
    from fmpy.util import read_csv
    from study import results
    from study.scenario import Criterion, Scenario

    r = run_pair(ticker, b_params={"fail_at": 2.5})
    crit = Criterion("B steps", "max", "B.n_steps", None, 2.0, None, None, 1.0)
    scenario = Scenario(path=tmp_path / "t.toml", name="t", description="test", start_time=2.0,
                        stop_time=3.0, output_interval=0.01, algorithm="gauss-seidel",
                        steps={"A": 0.01, "B": 0.1}, step_reasons={}, parameters={},
                        record=(), criteria=(crit,))
    verdicts = results.evaluate(scenario, r)
    assert not verdicts[0].passed and verdicts[0].reason == "the run is incomplete"
    folder = results.write(scenario, r, verdicts, tmp_path / "out", figures=False)
    assert "requested failure" in (folder / "INCOMPLETE").read_text()
    back = read_csv(folder / "results.csv")
    assert back.dtype.names == r.data.dtype.names
    np.testing.assert_array_equal(back["B.u_seen"], r.data["B.u_seen"])
    import json
    m = json.loads((folder / "metrics.json").read_text())
    assert m["complete"] is False and m["passed"] is False and "requested failure" in m["error"]


def test_parameter_error_at_initialization_names_the_fmu(ticker):
    r = run_pair(ticker, b_params={"fail_at": 5e9})   # above the declared maximum 1e9
    assert not r.complete and len(r.data) == 0
    assert "'B'" in r.error and "fail_at" in r.error and "maximum" in r.error


def test_base_step_is_the_gcd_and_odd_ratios_are_refused():
    base, ratios = base_step({"a": 0.02, "b": 0.03, "c": 0.5})
    assert float(base) == pytest.approx(0.01) and ratios == {"a": 2, "b": 3, "c": 50}
    with pytest.raises(ConfigurationError, match="ratio outer/inner = 3.33 is not an integer"):
        base_step({"inner": 0.01, "outer": 0.0333})
    with pytest.raises(ConfigurationError, match="not an integer"):
        base_step({"inner": 0.01, "outer": 0.0333333})
    assert base_step({"inner": 0.01, "outer": 0.015})[1] == {"inner": 2, "outer": 3}
    with pytest.raises(ConfigurationError, match="positive"):
        base_step({"inner": 0.0})


def test_setup_mistakes_are_refused_before_running(ticker):
    comps = [ComponentSetup("A", ticker, 0.01), ComponentSetup("B", ticker, 0.1)]
    with pytest.raises(ConfigurationError, match="not an integer multiple"):
        simulate(comps, TICKER_LINKS, ["A", "B"], 0.0, 1.05, 0.01, [])       # B's 0.1 s
    with pytest.raises(ConfigurationError, match="output interval"):
        simulate(comps, TICKER_LINKS, ["A", "B"], 0.0, 1.0, 0.015, [])
    with pytest.raises(ConfigurationError, match="has no variable 'nope'"):
        simulate(comps, [Connection("A", "nope", "B", "u")], ["A", "B"], 0.0, 1.0, 0.01, [])
    with pytest.raises(ConfigurationError, match="is input, expected output"):
        simulate(comps, [Connection("A", "u", "B", "u")], ["A", "B"], 0.0, 1.0, 0.01, [])
    with pytest.raises(ConfigurationError, match="fed twice"):
        simulate(comps, TICKER_LINKS + [Connection("A", "t_last", "B", "u")], ["A", "B"],
                 0.0, 1.0, 0.01, [])
    with pytest.raises(ConfigurationError, match="unit '1' feeds unit 's'"):
        simulate(comps, [Connection("A", "n_steps", "B", "u")], ["A", "B"], 0.0, 1.0, 0.01, [])
    with pytest.raises(ConfigurationError, match="recorded variable 'C.clock'"):
        simulate(comps, TICKER_LINKS, ["A", "B"], 0.0, 1.0, 0.01, ["C.clock"])
    with pytest.raises(ConfigurationError, match="algorithm"):
        simulate(comps, TICKER_LINKS, ["A", "B"], 0.0, 1.0, 0.01, [], algorithm="newton")


def test_many_runs_in_one_process(ticker):
    # FMU libraries stay loaded and are instantiated afresh: no leak of state
    first = run_pair(ticker, stop=2.2)
    for _ in range(3):
        again = run_pair(ticker, stop=2.2)
        np.testing.assert_array_equal(first.data, again.data)


def test_interrupt_keeps_the_rows_so_far(ticker):
    def interrupt(t, stop, wall):
        raise KeyboardInterrupt

    components = [ComponentSetup("A", ticker, 0.01, {}, True), ComponentSetup("B", ticker, 0.1)]
    r = simulate(components, TICKER_LINKS, ["A", "B"], 0.0, 1.0, 0.01, TICKER_RECORD,
                 progress=interrupt, progress_every=0.0)
    assert not r.complete and r.error.startswith("interrupted by the user at t = 0.01")
    assert len(r.data) == 2


def test_recorder_grows_in_chunks_without_a_table_for_the_whole_run():
    from cosim.master import Recorder

    rec = Recorder({}, [], chunk_rows=3)
    assert rec.rows == 0 and len(rec.result()) == 0
    for k in range(10):
        rec.sample(0.5 * k)
    assert rec.rows == 10 and len(rec._chunks) == 4          # 3 + 3 + 3 + 1 rows used
    np.testing.assert_array_equal(rec.result()["time"], 0.5 * np.arange(10))


def test_recorder_release_frees_each_chunk_once_copied():
    """result(release=True), the master's call at the end of a run: the same table, each
    chunk let go as soon as it is copied (a weak reference dies), the recorder empty."""
    import weakref

    from cosim.master import Recorder

    rec = Recorder({}, [], chunk_rows=3)
    for k in range(10):
        rec.sample(0.5 * k)
    kept = rec.result()
    first = weakref.ref(rec._chunks[0])
    released = rec.result(release=True)
    np.testing.assert_array_equal(released, kept)
    assert first() is None, "the first chunk outlived the copy"
    assert rec.rows == 0 and len(rec.result()) == 0


def test_small_chunks_record_the_same_result(ticker):
    components = [ComponentSetup("A", ticker, 0.01, {}, True), ComponentSetup("B", ticker, 0.1)]
    default = simulate(components, TICKER_LINKS, ["A", "B"], 2.0, 3.0, 0.01, TICKER_RECORD)
    chunked = simulate(components, TICKER_LINKS, ["A", "B"], 2.0, 3.0, 0.01, TICKER_RECORD,
                       chunk_rows=7)
    np.testing.assert_array_equal(default.data, chunked.data)


def test_a_failed_call_names_the_instance_through_the_one_helper(ticker):
    from cosim.instance import FMI2_ERROR, FMI2_WARNING, FmuCallError, FmuInstance

    inst = FmuInstance("probe", ticker)
    try:
        inst.check("fmi2DoStep", FMI2_WARNING, 1.0)          # a warning is not a failure
        with pytest.raises(FmuCallError, match=r"FMU 'probe': fmi2DoStep at t = 2.5 s returned "
                                                r"fmi2Error"):
            inst.check("fmi2DoStep", FMI2_ERROR, 2.5)
        assert inst.failed and inst.time == 2.5              # no further call after fmi2Error
    finally:
        inst.terminate_and_free()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_steps_counted_up_to_the_failure(ticker, algorithm):
    # B fails in its step at 2.5 s (tick 50); A, before it in the order, stepped at that tick
    r = run_pair(ticker, algorithm, b_params={"fail_at": 2.5})
    assert not r.complete and r.steps == {"A": 51, "B": 5}
    # fails at initialization: nothing stepped
    r = run_pair(ticker, algorithm, b_params={"fail_at": 5e9})
    assert not r.complete and r.steps == {"A": 0, "B": 0}


# ---------------------------------------------------------------------------
# The C loop (cosim/native/ticks.c) against the Python loop, its oracle


def _c_loop():
    from cosim.native import stepper_module

    module, why_not = stepper_module()
    if module is None:
        pytest.skip(f"the master's C loop is not available here: {why_not}")
    return module


def _both_loops(run_one):
    """``run_one(loop)`` with the Python and the C loop: the two results."""
    _c_loop()
    return run_one("python"), run_one("c")


def _same(python, c):
    assert python.data.dtype == c.data.dtype
    assert python.data.tobytes() == c.data.tobytes()        # bit for bit, NaN included
    assert (python.complete, python.error, python.steps) == (c.complete, c.error, c.steps)


@pytest.mark.parametrize("name, algorithm, stop", [
    ("paper_square_wave", "gauss-seidel", None),        # the paper's run, all 200 s
    ("paper_square_wave", "jacobi", 60.0),
    ("density_step", None, 60.0),                       # a parameter event between steps
    ("stuck_elevator", None, 60.0),                     # an action on a connection
    ("alpha_sensor_noise", None, 40.0),                 # noise on a connection, every step
])
def test_the_c_loop_gives_the_python_loops_table_bit_for_bit(built_fmus, name, algorithm, stop):
    import dataclasses

    from study.runner import prepare, run
    from study.scenario import load_scenario

    scenario = load_scenario(name)
    if stop is not None:
        scenario = dataclasses.replace(scenario, stop_time=min(scenario.stop_time, stop))
    setup = prepare(scenario)
    python, c = _both_loops(lambda loop: run(setup, algorithm=algorithm, loop=loop))
    assert c.complete, c.error
    _same(python, c)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_c_loop_fails_as_the_python_loop(ticker, algorithm):
    """A refusal mid-run (B's fmi2DoStep at 2.5 s): the same message, the same rows, the same
    step counts."""
    components = [ComponentSetup("A", ticker, 0.01, {}, True),
                  ComponentSetup("B", ticker, 0.1, {"fail_at": 2.5})]
    python, c = _both_loops(lambda loop: simulate(components, TICKER_LINKS, ["A", "B"], 2.0, 3.0, 0.01,
                                                  TICKER_RECORD, algorithm=algorithm, loop=loop))
    assert not c.complete and "requested failure" in c.error and len(c.data) == 51
    _same(python, c)


@pytest.fixture(scope="module")
def ticker3(ticker, tmp_path_factory):
    """The Ticker test FMU's FMI 3.0 version (as ``python build.py build`` derives fmus/fmi3/)."""
    from tooling import native

    return native.derive_fmi3(ticker, native.compile_binary(fmi_version=3),
                              tmp_path_factory.mktemp("ticker3") / "Ticker.fmu")


@pytest.fixture
def loops_ran(monkeypatch):
    """``{"c": calls of the C loop, "python": base ticks handed to the Python loop}`` of
    the runs made while the test runs (cosim.execution.Run)."""
    from cosim.execution import Run

    ran = {"c": 0, "python": 0}
    native_ticks, python_ticks = Run._native_ticks, Run._python_ticks

    def counted_native(self, stepper, k_from, k_to):
        ran["c"] += 1
        return native_ticks(self, stepper, k_from, k_to)

    def counted_python(self, k_from, k_to):
        ran["python"] += k_to - k_from
        return python_ticks(self, k_from, k_to)
    monkeypatch.setattr(Run, "_native_ticks", counted_native)
    monkeypatch.setattr(Run, "_python_ticks", counted_python)
    return ran


@pytest.mark.parametrize("name, algorithm, stop", [
    ("paper_square_wave", "gauss-seidel", 40.0),
    ("paper_square_wave", "jacobi", 40.0),
    ("density_step", "jacobi", 60.0),                   # a parameter event between steps
    ("stuck_elevator", None, 60.0),                     # an action on a connection
])
def test_the_c_loop_steps_fmi3_fmus_as_the_python_loop_bit_for_bit(built_fmus, loops_ran, name,
                                                                  algorithm, stop):
    """fmi3SetFloat64 / fmi3DoStep / fmi3GetFloat64 and the recorder's fmi3GetFloat64 and
    fmi3GetBoolean reads in C: the Python loop's table; the C loop stepped the run."""
    import dataclasses

    from cosim.instance import model_info
    from study.runner import prepare, run
    from study.scenario import load_scenario
    from tooling.build import FMI3_DIR

    scenario = load_scenario(name)
    setup = prepare(dataclasses.replace(scenario, stop_time=min(scenario.stop_time, stop)), FMI3_DIR)
    assert {model_info(c.path).fmi_version for c in setup.components} == {"3.0"}
    python = run(setup, algorithm=algorithm, loop="python")
    ticks = loops_ran["python"]
    assert loops_ran["c"] == 0 and ticks == round(python.simulated_time / python.base_step)
    c = run(setup, algorithm=algorithm, loop="c")
    assert c.complete, c.error
    _same(python, c)
    assert loops_ran["c"] > 0
    if name != "stuck_elevator":    # there the plant, stepped at every tick, has an action on its input
        assert loops_ran["python"] == ticks             # no tick of the C run handed to Python


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_c_loop_fails_on_fmi3_fmus_as_the_python_loop(ticker3, loops_ran, algorithm):
    """A refusal mid-run of an FMI 3.0 FMU (B's fmi3DoStep at 2.5 s) in the C loop: the
    Python loop's message, rows and step counts; the recorder's fmi3GetInt32 read in C too."""
    components = [ComponentSetup("A", ticker3, 0.01, {}, True),
                  ComponentSetup("B", ticker3, 0.1, {"fail_at": 2.5})]
    _c_loop()
    runs = {}
    for loop in ("python", "c"):
        handed = loops_ran["python"]
        runs[loop] = simulate(components, TICKER_LINKS, ["A", "B"], 2.0, 3.0, 0.01, TICKER_RECORD,
                              algorithm=algorithm, loop=loop)
    python, c = runs["python"], runs["c"]
    assert not c.complete and len(c.data) == 51
    assert "'B'" in c.error and "fmi3DoStep" in c.error and "t = 2.5 s" in c.error
    assert "requested failure" in c.error
    _same(python, c)
    assert loops_ran["c"] == 1 and loops_ran["python"] == handed     # the C run: C only


@pytest.mark.parametrize("chunk_rows", [1, 7, 4096])
def test_the_c_loop_fills_chunks_as_the_recorder(ticker, chunk_rows):
    components = [ComponentSetup("A", ticker, 0.01, {}, True), ComponentSetup("B", ticker, 0.1)]
    python, c = _both_loops(lambda loop: simulate(components, TICKER_LINKS, ["A", "B"], 2.0, 5.0, 0.02,
                                                  TICKER_RECORD, chunk_rows=chunk_rows, loop=loop))
    _same(python, c)


def test_without_the_c_loop_the_python_loop_runs_and_the_run_says_so(ticker, monkeypatch):
    from cosim import native

    components = [ComponentSetup("A", ticker, 0.01, {}, True), ComponentSetup("B", ticker, 0.1)]
    reference = simulate(components, TICKER_LINKS, ["A", "B"], 2.0, 3.0, 0.01, TICKER_RECORD,
                         loop="python")
    assert reference.notes == []
    monkeypatch.setattr(native, "stepper_module",
                        lambda: (None, "no C compiler: 'cc' is not on the PATH"))
    r = simulate(components, TICKER_LINKS, ["A", "B"], 2.0, 3.0, 0.01, TICKER_RECORD)
    assert r.notes == ["the master's C loop is not available (no C compiler: 'cc' is not on "
                       "the PATH): its Python loop ran (the same results, slower)"]
    _same(reference, r)
    with pytest.raises(ConfigurationError, match="loop 'c': the master's C loop is not available"):
        simulate(components, TICKER_LINKS, ["A", "B"], 2.0, 3.0, 0.01, TICKER_RECORD, loop="c")
    with pytest.raises(ConfigurationError, match="loop 'fast': expected one of"):
        simulate(components, TICKER_LINKS, ["A", "B"], 2.0, 3.0, 0.01, TICKER_RECORD, loop="fast")


def test_cosim_loop_python_in_the_environment_selects_the_python_loop(monkeypatch):
    from cosim import native

    monkeypatch.setenv("COSIM_LOOP", "python")
    assert native.stepper_module() == (None, "COSIM_LOOP=python")


def test_the_stepper_refuses_bad_records_without_crashing():
    module = _c_loop()
    good_fmu = (1, 2, 3, 4, 5, 6, 1, 7, 8, 1, 2, 0.1, 1, False, ((0, 0, 0),))

    def make(fmus=(good_fmu,), row_copies=(), reads=(), width=2):
        return module.Stepper(fmus, row_copies, reads, False, 0.0, 0.1, 1, width, None)

    make()                                                         # well formed (never run)
    for fmus, row_copies, reads, message in [
            ((), (), (), "fmus not empty"),
            (((1, 2),), (), (), "a tuple of 15 items"),
            (((0, *good_fmu[1:]),), (), (), "component is a null address"),
            (((*good_fmu[:10], 4, *good_fmu[11:]),), (), (), r"FMI version = 4 is outside \[2, 4\)"),
            (((*good_fmu[:14], ((1, 0, 0),)),), (), (), r"copy source = 1 is outside \[0, 1\)"),
            (((*good_fmu[:14], ((0, 1, 0),)),), (), (), "copy output = 1"),
            (((*good_fmu[:6], 0, *good_fmu[7:]),), (), (), "copies into an FMU without inputs"),
            ((good_fmu,), ((2, 0, 0),), (), r"row copy column = 2 is outside \[1, 2\)"),
            ((good_fmu,), (), ((6, 1, 1, 1, 1, (1,)),), "read kind = 6"),
            ((good_fmu,), (), ((0, 1, 1, 1, 1, ()),), "non-empty tuple"),
            ((good_fmu,), (), ((0, 1, 1, 1, 1, (5,)),), "read position = 5")]:
        with pytest.raises((TypeError, ValueError), match=message):
            make(fmus, row_copies, reads)
    stepper = make()
    for args, message in [((0, 1, np.zeros((4, 3)), 0, 1), "2-D float64 array of 2 columns"),
                          ((0, 1, np.zeros((4, 2), dtype=np.float32), 0, 1), "float64"),
                          ((0, 1, np.zeros(4), 0, 1), "2-D"),
                          ((2, 1, np.zeros((4, 2)), 0, 1), "k_from <= k_to"),
                          ((0, 1, np.zeros((4, 2)), 0, 5), "row_limit <= rows of chunk"),
                          ((0, 1, np.zeros((4, 2))[:, :1], 0, 1), "contiguous")]:
        with pytest.raises((TypeError, ValueError, BufferError), match=message):
            stepper.run(*args)
    with pytest.raises(RuntimeError, match="not initialized"):
        module.Stepper.__new__(module.Stepper).run(0, 1, np.zeros((1, 2)), 0, 0)


def test_the_stepper_on_fake_fmus_steps_copies_records_and_stops_as_documented():
    """ticks.c on ctypes callbacks standing in for two FMUs: A every tick, B every second
    tick fed A's output; Gauss-Seidel order, hand-over, rows, and each way it stops."""
    import ctypes

    module = _c_loop()
    calls = []
    status = {"step": {}, "read": 0}
    values = {1: 0.0, 2: 0.0}          # per component: the value its outputs report
    SET = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint),
                           ctypes.c_size_t, ctypes.POINTER(ctypes.c_double))
    STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                            ctypes.c_int)
    GETI = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint),
                            ctypes.c_size_t, ctypes.POINTER(ctypes.c_int))

    @SET
    def set_real(c, vrs, n, v):
        calls.append(("set", c, v[0]))
        return 0

    @STEP
    def do_step(c, t, h, flag):
        calls.append(("step", c, t))
        values[c] = t + h
        return status["step"].get((c, t), 0)

    @SET
    def get_real(c, vrs, n, v):
        v[0] = values[c]
        calls.append(("get", c))
        return 0

    @GETI
    def get_integer(c, vrs, n, v):
        v[0] = 7
        return status["read"]

    address = lambda x: ctypes.cast(x, ctypes.c_void_p).value      # noqa: E731
    vrs = (ctypes.c_uint * 1)(0)
    buffers = {name: (ctypes.c_double * 1)() for name in ("a_in", "a_out", "b_in", "b_out")}
    int_buffer = (ctypes.c_int * 1)()

    def fmu(component, inputs, outputs, ratio, python, copies):
        return (component, address(set_real), address(do_step), address(get_real),
                ctypes.addressof(vrs), ctypes.addressof(buffers[inputs]), 1,
                ctypes.addressof(vrs), ctypes.addressof(buffers[outputs]), 1, 2,
                0.5 * ratio, ratio, python, copies)

    def stepper(b_python=False, jacobi=False):
        fmus = (fmu(1, "a_in", "a_out", 1, False, ()),
                fmu(2, "b_in", "b_out", 2, b_python, ((0, 0, 0),)))
        reads = ((1, address(get_integer), 2, ctypes.addressof(vrs),
                  ctypes.addressof(int_buffer), (3,)),)
        return module.Stepper(fmus, ((1, 0, 0), (2, 1, 0)), reads, jacobi, 10.0, 0.5, 1, 4,
                              (buffers, int_buffer))

    chunk = np.full((8, 4), np.nan)
    assert stepper().run(0, 3, chunk, 0, 8) == (module.DONE, 3, 3, 0, 0, 0)
    # tick 0: A steps at 10.0, B (fed A's new output 10.5) at 10.0; tick 1: A; tick 2: both
    assert calls == [("step", 1, 10.0), ("get", 1), ("set", 2, 10.5), ("step", 2, 10.0),
                     ("get", 2), ("step", 1, 10.5), ("get", 1),
                     ("step", 1, 11.0), ("get", 1), ("set", 2, 11.5), ("step", 2, 11.0),
                     ("get", 2)]
    np.testing.assert_array_equal(chunk[:3], [[10.5, 10.5, 11.0, 7.0], [11.0, 11.0, 11.0, 7.0],
                                              [11.5, 11.5, 12.0, 7.0]])
    assert np.isnan(chunk[3:]).all()
    calls.clear()                          # Jacobi: both step on the old values, then read
    assert stepper(jacobi=True).run(0, 1, chunk, 0, 8)[0] == module.DONE
    assert calls == [("step", 1, 10.0), ("set", 2, 11.5), ("step", 2, 10.0), ("get", 1), ("get", 2)]
    # the ways it stops: a tick for Python, a full chunk, a refused step, a refused read
    assert stepper(b_python=True).run(1, 3, chunk, 0, 8)[:3] == (module.PYTHON_TICK, 2, 1)
    assert stepper().run(0, 3, chunk, 5, 6)[:3] == (module.SAMPLE, 1, 6)
    status["step"][(2, 11.0)] = 3
    assert stepper().run(0, 3, chunk, 0, 8) == (module.STEP_FAILED, 2, 2, 1, 1, 3)
    status["read"] = 4
    assert stepper().run(0, 3, chunk, 0, 8) == (module.READ_FAILED, 0, 0, 0, 0, 4)


def test_the_stepper_calls_fmi3_functions_with_nvalues_and_the_four_step_results():
    """ticks.c on ctypes callbacks standing in for an FMI 3.0 FMU: fmi3SetFloat64 and
    fmi3GetFloat64 with nValues = the count, fmi3DoStep with noSetFMUStatePriorToCurrentPoint
    true and four writable results (ignored), the recorder's fmi3GetInt32 and fmi3GetBoolean
    reads (a C bool each: 1.0 and 0.0)."""
    import ctypes

    module = _c_loop()
    calls = []
    uint_p, double_p = ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_double)
    SET = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, uint_p, ctypes.c_size_t, double_p,
                           ctypes.c_size_t)
    STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                            ctypes.c_bool, ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_bool),
                            ctypes.POINTER(ctypes.c_bool), double_p)
    GETI = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, uint_p, ctypes.c_size_t,
                            ctypes.POINTER(ctypes.c_int32), ctypes.c_size_t)
    GETB = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, uint_p, ctypes.c_size_t,
                            ctypes.POINTER(ctypes.c_bool), ctypes.c_size_t)

    @SET
    def set_float64(c, vrs, n, v, n_values):
        calls.append(("set", n, n_values, v[0], v[1]))
        return 0

    @STEP
    def do_step(c, t, h, no_set_prior, event, terminate, early, last):
        calls.append(("step", t, h, no_set_prior))
        event[0] = terminate[0] = early[0] = True       # ignored, as by the Python loop
        last[0] = t + h
        return 1                                        # fmi3Warning: not a refusal

    @SET
    def get_float64(c, vrs, n, v, n_values):
        calls.append(("get", n, n_values))
        v[0], v[1] = 1.5, 2.5
        return 0

    @GETI
    def get_int32(c, vrs, n, v, n_values):
        calls.append(("int32", n, n_values))
        v[0] = -7
        return 0

    @GETB
    def get_boolean(c, vrs, n, v, n_values):
        calls.append(("boolean", n, n_values))
        v[0], v[1] = True, False
        return 0

    address = lambda x: ctypes.cast(x, ctypes.c_void_p).value      # noqa: E731
    vrs = (ctypes.c_uint * 2)(0, 1)
    inputs, outputs = (ctypes.c_double * 2)(), (ctypes.c_double * 2)()
    ints, flags = (ctypes.c_int32 * 1)(), (ctypes.c_bool * 2)()
    fmu = (1, address(set_float64), address(do_step), address(get_float64), ctypes.addressof(vrs),
           ctypes.addressof(inputs), 2, ctypes.addressof(vrs), ctypes.addressof(outputs), 2, 3,
           0.5, 1, False, ((0, 1, 0), (0, 0, 1)))
    reads = ((4, address(get_int32), 1, ctypes.addressof(vrs), ctypes.addressof(ints), (3,)),
             (5, address(get_boolean), 1, ctypes.addressof(vrs), ctypes.addressof(flags), (4, 2)))
    stepper = module.Stepper((fmu,), ((1, 0, 0),), reads, False, 10.0, 0.5, 1, 5,
                             (vrs, inputs, outputs, ints, flags))
    chunk = np.full((4, 5), np.nan)
    assert stepper.run(0, 2, chunk, 0, 4) == (module.DONE, 2, 2, 0, 0, 0)
    assert calls == [("set", 2, 2, 0.0, 0.0), ("step", 10.0, 0.5, True), ("get", 2, 2),
                     ("int32", 1, 1), ("boolean", 2, 2),
                     ("set", 2, 2, 2.5, 1.5), ("step", 10.5, 0.5, True), ("get", 2, 2),
                     ("int32", 1, 1), ("boolean", 2, 2)]
    np.testing.assert_array_equal(chunk[:2], [[10.5, 1.5, 0.0, -7.0, 1.0], [11.0, 1.5, 0.0, -7.0, 1.0]])
