"""What runs inside an FMU imports only the standard library and what the FMU
carries (issue 18, item 3): each FMU class, and each built FMU through the
binary's bootstrap, runs in a child interpreter in which numpy and scipy
cannot be imported, and gives the same numbers bit for bit.
"""

import json
import zipfile

import pytest

from helpers import ROOT, python_json

# The FMUs: (model name, adapter module in the source tree, class).
ADAPTERS = (("HypersonicVehicle", "plant.hsv_plant_fmu", "HypersonicVehicle"),
            ("CommandGenerator", "controllers.hsv_command_fmu", "CommandGenerator"),
            ("OuterLoop", "controllers.hsv_outer_loop_fmu", "OuterLoop"),
            ("InnerLoop", "controllers.hsv_inner_loop_fmu", "InnerLoop"))

# Run in the child: argv[1] "blocked" or "open", argv[2] "source" or "fmu",
# argv[3] JSON [[name, module or resources folder, class or GUID], ...].
# Prints one JSON line: per FMU its Real and Boolean values after 20 steps
# (hex), then {module: file} of the modules outside the standard library the runs imported.
_CHILD = r'''
import json, sys

class NoNumpy:
    """Refuse numpy and scipy, naming the module that asked."""
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in ("numpy", "scipy"):
            raise ImportError(f"{name} is blocked: the FMU runtime must not import it")
        return None

if sys.argv[1] == "blocked":
    sys.meta_path.insert(0, NoNumpy())
before = set(sys.modules)
results = {}
for name, where, what in json.loads(sys.argv[3]):
    if sys.argv[2] == "source":
        import importlib
        sys.path.insert(0, sys.argv[4])
        slave = getattr(importlib.import_module(where), what)(instance_name=name)
    else:
        ns = {"__name__": "fmi2_python_bootstrap", "STARTED_BY_BINARY": False}
        with open(where + "/fmu_common/native/bootstrap.py") as f:
            exec(compile(f.read(), "bootstrap.py", "exec"), ns)
        slave = ns["instantiate"](where, name, what, False, False)[0]
    vr = {v.name: r for r, v in slave.vars.items()}
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    if name == "OuterLoop":   # 940 ft/s below the command: throttle limited, V'' from the Jacobian
        slave.set_real([vr["V_d"]], [16000.0])
    t = 0.0
    for _ in range(20):
        assert slave.do_step(t, 0.01)
        t += 0.01
    reals = sorted(r for r, v in slave.vars.items() if type(v).__name__ == "Real")
    bools = sorted(r for r, v in slave.vars.items() if type(v).__name__ == "Boolean")
    results[name] = {"reals": [x.hex() for x in slave.get_real(reals)],
                     "booleans": {slave.vars[r].name: b for r, b in zip(bools, slave.get_boolean(bools))}}
    slave.terminate()
imported = {m: getattr(sys.modules[m], "__file__", None) for m in set(sys.modules) - before
            if m.partition(".")[0] not in sys.stdlib_module_names}
print(json.dumps({"results": results, "imported": imported}))
'''


def _source_run(mode):
    # -I: no PYTHONPATH, no user site; pythonfmu comes from the installed package
    return python_json(_CHILD, mode, "source", json.dumps(ADAPTERS), str(ROOT), flags=("-I",),
                       timeout=600)


@pytest.fixture(scope="module")
def source_open():
    return _source_run("open")


def test_fmu_classes_run_with_numpy_blocked(source_open):
    blocked = _source_run("blocked")
    assert blocked["results"] == source_open["results"]
    packages = {m.partition(".")[0] for m in blocked["imported"]}
    assert packages == {"fmu_common", "plant", "controllers", "pythonfmu"}, packages
    assert blocked["results"]["OuterLoop"]["booleans"]["throttle_limited"]   # the Jacobian's path ran


def test_built_fmus_run_from_their_resources_with_numpy_blocked(built_fmus, tmp_path, source_open):
    """Each FMU's own resources (its compiled runtime, its pythonfmu), loaded by the
    binary's bootstrap in an interpreter without site-packages (-I -S) and with
    numpy and scipy refused: the numbers of the source tree's classes, bit for bit."""
    fmus = []
    for name, _, _ in ADAPTERS:
        folder = tmp_path / name
        with zipfile.ZipFile(built_fmus[name]) as zf:
            zf.extractall(folder)
            record = dict(line.split("=", 1) for line in
                          zf.read("resources/fmi2_python.txt").decode().splitlines() if "=" in line)
        fmus.append((name, str(folder / "resources"), record["guid"]))
    ran = python_json(_CHILD, "blocked", "fmu", json.dumps(fmus), flags=("-I", "-S"), timeout=600)
    assert ran["results"] == source_open["results"]
    outside = {m: f for m, f in ran["imported"].items()
               if f is not None and not f.startswith(str(tmp_path))}
    assert not outside, outside      # everything beyond the standard library: from the FMUs
    assert ran["imported"]["plant.model"].endswith(".so")    # the compiled runtime ran
