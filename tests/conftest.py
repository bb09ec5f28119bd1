"""Shared fixtures and markers: the FMUs are built once per test session, from the sources.

The project root is on ``sys.path`` through pytest's ``pythonpath`` option
and the markers are registered in ``pyproject.toml``.  A test is marked here
from the fixtures it uses, directly or through other fixtures
(:data:`FIXTURE_MARKERS`), so that a new test that requests ``built_fmus``
is ``fmu`` without a line of its own; the few tests that build, host or
schedule without such a fixture carry their marker in their file.
"""

import pytest

# The source tree's packages, imported before any test loads an FMU: a
# pythonfmu FMU loaded into this process would otherwise supply them from its
# own resources folder (fmu_common/bundle.py), and tooling.build would then
# look for the FMUs next to that folder instead of in fmus/.
import controllers  # noqa: F401
import tooling.build  # noqa: F401
import plant  # noqa: F401


# fixture -> the markers of every test that uses it.  Each name is one fixture
# of the test suite (tests/tooling/test_packaging.py checks that it is defined once).
FIXTURE_MARKERS = {
    "built_fmus": ("fmu",),     # below: the project's FMUs
    "ticker": ("fmu",),         # below: the Ticker test FMU
    "probe": ("fmu",),          # runtime/test_native_binary.py: the probe FMU
    "other_probe": ("fmu",),    # runtime/test_native_binary.py: a second build of it
    "leaky_fmu": ("fmu",),      # interop/test_interop_fmus.py: an FMU broken on purpose
    "probes": ("fmu",),         # interop/test_interop_ssp.py: the clock and echo FMUs
    "scratch_build": ("fmu",),  # runtime/test_compiled_runtime.py: a build into tmp_path
    "c_host": ("hosts",),       # below: the C test host
    "two_workers": ("dask",),   # campaigns/test_campaign.py: a campaign on 2 Dask workers
    "finished": ("dask",),      # campaigns/test_campaign_safety.py: a campaign on 2 Dask workers
}


def pytest_collection_modifyitems(items):
    """Add the markers of :data:`FIXTURE_MARKERS` from each test's fixture closure."""
    for item in items:
        used = set(getattr(item, "fixturenames", ()))
        for fixture in used & FIXTURE_MARKERS.keys():
            for name in FIXTURE_MARKERS[fixture]:
                item.add_marker(name)


@pytest.fixture(scope="session")
def built_fmus():
    """Build (if needed) every FMU and return {model name: path}."""
    from tooling.build import build_all

    paths = build_all(log=lambda *_: None)
    return {p.stem: p for p in paths}


@pytest.fixture(scope="session")
def unzipped_fmus(built_fmus):
    """{model name: (FMU path, fmpy's model description, the FMU extracted to a
    temporary folder)} for the four FMUs, extracted once; read it, write nothing in it."""
    import shutil

    from fmpy import extract, read_model_description

    result = {}
    for name, path in built_fmus.items():
        result[name] = (str(path), read_model_description(str(path)), extract(str(path)))
    yield result
    for _, _, folder in result.values():
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def infos(built_fmus, request):
    """The FMUs' model information (``prepare(scenario).infos``) that
    ``campaigns.plan`` checks a campaign against, of the scenario that the test
    module names in ``INFOS_SCENARIO`` (default: ``paper_square_wave``)."""
    from study.runner import prepare
    from study.scenario import load_scenario

    return prepare(load_scenario(getattr(request.module, "INFOS_SCENARIO",
                                         "paper_square_wave"))).infos


@pytest.fixture(scope="module")
def fmu_path(built_fmus, request):
    """The path of the built FMU that the test module names in ``FMU`` (a model name)."""
    name = getattr(request.module, "FMU", None)
    assert name in built_fmus, f"{request.module.__file__}: FMU = {name!r} names none of {sorted(built_fmus)}"
    return built_fmus[name]


@pytest.fixture(scope="session")
def ticker(tmp_path_factory):
    """The Ticker test FMU (tests/engine/master_fmus/cosim_ticker.py), built once:
    the master's tests and the events' tests run pairs of it."""
    from helpers import build_ticker

    return build_ticker(tmp_path_factory.mktemp("ticker"))


@pytest.fixture(scope="session")
def c_host(tmp_path_factory):
    """tests/c_host/host.c compiled against fmpy's FMI 2.0 headers (run it with
    ``portable_host.run_host``)."""
    import portable_host

    return portable_host.compile_c_host(tmp_path_factory.mktemp("c_host"))


@pytest.fixture(scope="session")
def extracted(built_fmus, tmp_path_factory):
    """{model name: (folder, GUID, {variable: value reference})} of the four FMUs,
    each unzipped once for the C host (``portable_host.extract``), which may
    write in it (unlike ``unzipped_fmus``)."""
    import portable_host

    root = tmp_path_factory.mktemp("extracted")
    return {name: portable_host.extract(path, root / name) for name, path in built_fmus.items()}
