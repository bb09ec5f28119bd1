"""The direct loop (study/direct.py) is one loop over the system description.

Each component steps its model's ``update`` (the model shape,
fmu_common/adapter.py) at its own step, fed by study/system.py's
connections; what it computes equals the master's bit for bit
(tests/study/test_master_direct.py, tests/study/test_paper_reference.py).
"""

import dataclasses

import pytest

from study import direct, system
from study.scenario import load_scenario


def test_the_inputs_are_wired_from_the_connections():
    modules = direct.models()
    names = system.SIGNAL_FLOW_ORDER
    spans = dict(zip(names, direct.wiring(modules, names)))
    command, outer, inner, plant = (names.index(n) for n in ("command", "outer", "inner", "plant"))
    assert spans["command"] == ()
    # V..q from the plant, the filtered altitude command and the velocity command
    assert spans["outer"] == ((plant, 0, 5), (command, 1, 5), (command, 6, 8))
    assert spans["inner"] == ((plant, 0, 5), (outer, 1, 5))
    assert spans["plant"] == ((inner, 0, 1), (outer, 0, 1))
    for name in names:
        wired = [modules[names[i]].Outputs._fields[j] for i, lo, hi in spans[name]
                 for j in range(lo, hi)]
        assert len(wired) == len(modules[name].Inputs._fields)


def test_an_input_no_connection_feeds_is_named():
    modules = dict(direct.models())

    class Inputs(tuple):
        _fields = ("delta_e", "beta_c", "wind")

    modules["plant"] = type("Plant", (), {"Inputs": Inputs,
                                          "Outputs": modules["plant"].Outputs})
    with pytest.raises(KeyError, match="no connection feeds plant.wind"):
        direct.wiring(modules, system.SIGNAL_FLOW_ORDER)


def test_each_component_steps_its_models_update_at_its_own_step(monkeypatch):
    scenario = dataclasses.replace(load_scenario("paper_square_wave"), stop_time=0.2)
    steps = dict(scenario.steps)
    calls = {}
    for name, module in direct.models().items():
        def counted(t, dt, x, u, p, _update=module.update, _name=name):
            calls.setdefault(_name, []).append((t, dt))
            return _update(t, dt, x, u, p)
        monkeypatch.setattr(module, "update", counted)
    direct.run_direct(scenario)
    for name, step in steps.items():
        n = round(0.2 / step)
        assert [dt for _, dt in calls[name]] == pytest.approx([step] * n), name
        assert [t for t, _ in calls[name]] == pytest.approx([i * step for i in range(n)]), name
