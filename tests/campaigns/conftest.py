"""The fixture the campaign test files share (their plain helpers are in tests/helpers.py)."""

import pytest


@pytest.fixture(scope="module")
def infos(built_fmus, request):
    """The FMUs' model information (``prepare(scenario).infos``) that
    ``campaigns.plan`` checks a campaign against, of the scenario that the test
    module names in ``INFOS_SCENARIO`` (default: ``paper_square_wave``)."""
    from study.runner import prepare
    from study.scenario import load_scenario

    return prepare(load_scenario(getattr(request.module, "INFOS_SCENARIO",
                                         "paper_square_wave"))).infos
