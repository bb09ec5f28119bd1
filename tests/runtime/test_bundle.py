"""FMUs share one interpreter: bundled packages are complete and from one build.

Each case runs in a fresh interpreter (the test process already holds the
source tree's packages in ``sys.modules``).
"""

import json
import shutil
import subprocess
import sys
import zipfile

from fmu_common import bundle
from helpers import ROOT


# Simulates FMUs one after another in one process, as a user of fmpy's
# simulate_fmu would; prints one line per FMU.
_RUN_IN_SEQUENCE = r"""
import sys
from fmpy import simulate_fmu
measured = {"V": 15060.0, "h": 110000.0, "alpha": 0.0312}
for path in sys.argv[1:]:
    name = path.rsplit("/", 1)[-1][:-4]
    start = {k: v for k, v in measured.items()} if name in ("OuterLoop", "InnerLoop") else {}
    try:
        simulate_fmu(path, stop_time=0.1, step_size=0.01, start_values=start, debug_logging=True,
                     logger=lambda env, inst, status, cat, msg: print("log:", msg.decode()))
        print(name, "ok")
    except Exception as exc:
        print(name, "failed", exc)
"""


def _run(paths, tmp_path):
    script = tmp_path / "sequence.py"
    script.write_text(_RUN_IN_SEQUENCE)
    done = subprocess.run([sys.executable, str(script), *map(str, paths)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    return done.stdout + done.stderr


def test_every_fmu_instantiates_after_the_others_folders_are_gone(built_fmus, tmp_path):
    # simulate_fmu deletes each extraction: the packages the first FMU loaded
    # stay in sys.modules pointing at a removed folder; the later FMUs still
    # find every submodule they need.
    order = ["HypersonicVehicle", "OuterLoop", "InnerLoop", "CommandGenerator"]
    out = _run([built_fmus[n] for n in order], tmp_path)
    said = [line for line in out.strip().splitlines() if not line.startswith("log: runtime:")]
    assert [line.split()[:2] for line in said[-4:]] == [[n, "ok"] for n in order], out


def test_fmus_from_two_builds_are_refused_by_package_name(built_fmus, tmp_path):
    # A copy of the plant FMU "from another build": one bundled file changed,
    # its manifest updated as the build would.
    tree = tmp_path / "tree"
    with zipfile.ZipFile(built_fmus["HypersonicVehicle"]) as zf:
        zf.extractall(tree)
    model = tree / "resources" / "plant" / "model.py"
    model.write_text(model.read_text() + "\n# another build\n")
    manifest_path = tree / "resources" / bundle.MANIFEST
    manifest = json.loads(manifest_path.read_text())
    manifest["plant"] = bundle.package_hash(tree / "resources" / "plant")
    manifest_path.write_text(json.dumps(manifest))
    other = tmp_path / "other" / "HypersonicVehicle.fmu"
    other.parent.mkdir()
    with zipfile.ZipFile(other, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(tree.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(tree).as_posix())
    out = _run([built_fmus["HypersonicVehicle"], other], tmp_path)
    assert "HypersonicVehicle ok" in out, out
    assert "package 'plant' already loaded in this process" in out, out
    assert "differs from the one bundled in this FMU" in out, out


def test_manifest_matches_the_sources_and_ignores_adapter_scripts(built_fmus, tmp_path):
    with zipfile.ZipFile(built_fmus["InnerLoop"]) as zf:
        manifest = json.loads(zf.read(f"resources/{bundle.MANIFEST}"))
    assert set(manifest) == {"controllers", "plant", "fmu_common"}
    for package, digest in manifest.items():
        assert digest == bundle.package_hash(ROOT / package), package
    copy = tmp_path / "plant"
    shutil.copytree(ROOT / "plant", copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = bundle.package_hash(copy)
    (copy / "hsv_new_fmu.py").write_text("# an adapter script\n")
    assert bundle.package_hash(copy) == before
    (copy / "model.py").write_text((copy / "model.py").read_text() + "\n# changed\n")
    assert bundle.package_hash(copy) != before
