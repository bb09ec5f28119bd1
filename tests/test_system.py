"""The system description (study/system.py) against the built FMUs."""


def test_default_steps_are_the_fmus_default_experiments(built_fmus):
    """The system's default step of each component is its FMU's DefaultExperiment
    stepSize, so a tool that reads only the FMU gets the step we measured."""
    from fmpy import read_model_description

    from study import system

    for c in system.COMPONENTS:
        md = read_model_description(str(built_fmus[c.model]))
        assert float(md.defaultExperiment.stepSize) == c.step_size, c.model


def test_the_signals_exist_in_the_built_fmus_with_their_units(built_fmus):
    """Every column of study/signals.py names a variable of its component's FMU,
    and the units written there are the FMUs' own."""
    from fmpy import read_model_description

    from study import signals, system

    variables = {}
    for c in system.COMPONENTS:
        md = read_model_description(str(built_fmus[c.model]))
        variables.update({f"{c.name}.{v.name}": v for v in md.modelVariables})
    columns = (set(signals.PLANT_STATE) | set(signals.FIGURE_SIGNALS) | set(signals.DIRECT_SIGNALS)
               | {s for pair in signals.TRAJECTORY_SIGNALS.values() for s in pair if s})
    assert sorted(columns - set(variables)) == []
    assert {c: variables[c].unit for c in signals.UNITS} == signals.UNITS
