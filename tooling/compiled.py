"""Compile the FMUs' pure mathematics with mypyc: the *compiled runtime tree*.

The Python sources stay the one definition of every equation: mypyc (the
compiler of mypy, ``docs/compiled-runtime.md``) translates the type-annotated
modules of :data:`COMPILED_MODULES` into C extension modules with the same
floating-point operations in the same order, so results are bit-identical
to the interpreted sources (``tests/runtime/test_compiled_runtime.py``), and faster
(``benchmarks/bench_cosim.py`` measures by how much).

:func:`compiled_tree` produces ``fmus/.compiled/<fingerprint>/`` (build
output, git-ignored): the run-time packages (``tooling.build.RUNTIME``) as
every FMU bundles them, their ``*.py`` sources with each compiled module's
extension (``model.cpython-311-x86_64-linux-gnu.so``) beside it, and at the
top mypyc's shared library (``hsv_runtime_<fingerprint>__mypyc.cpython-...so``,
which holds the code of all compiled modules; each module's own extension is
a small shim that imports it).  Python's import system prefers an extension
module to the ``.py`` of the same name in the same folder, and ignores
extensions built for another interpreter (their file name carries its ABI
tag), so the tree works interpreted wherever the compiled code cannot load.

The compile runs in a temporary folder outside the source tree, never in
place: a stale extension beside a ``.py`` of the source tree would shadow
the edited source (``tooling.build`` refuses to build from such a tree).
It is cached by :func:`fingerprint`: the sources of the run-time packages,
the module list, mypy's version, every flag, the interpreter.  The shared
library's name carries the fingerprint, so the extensions of two builds can
never bind to each other's code in one process.

Flags: mypyc's own (``-O3 -g1 -Werror ...``, after the interpreter's
``CFLAGS``), then :data:`EXTRA_CFLAGS`: ``-ffp-contract=off`` forbids the C
compiler to fuse ``a * b + c`` into one fused multiply-add (one rounding
instead of two: not what the interpreter computes; gcc's default for GNU C
is ``-ffp-contract=fast``, which fuses as soon as the target has FMA, e.g.
with ``-march=native`` in ``CFLAGS``), and ``-fno-fast-math`` keeps IEEE
semantics against a ``CFLAGS`` that asks otherwise.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from cosim.native import first_error


ROOT = Path(__file__).resolve().parent.parent
TREE_DIR = ROOT / "fmus" / ".compiled"

# The modules mypyc compiles: the pure mathematics of the hot path, and the
# binary's stepping protocol on plain values (fmu_common/step_kernel.py: the
# StepKernel whose step the binary calls, a native class of its own).
# FmuBase and the FMU adapters subclass pythonfmu's Fmi2Slave (interpreted
# classes mypyc cannot derive from) and stay interpreted, like every package
# __init__ (so a package imports the same submodules either way).
COMPILED_MODULES: tuple[str, ...] = (
    "fmu_common/step_kernel.py",
    "plant/state.py",
    "plant/parameters.py",
    "plant/equations.py",
    "plant/linearization.py",
    "plant/integration.py",
    "plant/trim.py",
    "plant/model.py",
    "controllers/regular_form.py",
    "controllers/ts_fuzzy.py",
    "controllers/smc.py",
    "controllers/inner_loop.py",
    "controllers/outer_loop.py",
    "controllers/command.py",
)

# The run-time packages copied into the tree (tooling.build.RUNTIME; not
# imported from there: tooling.build imports this module).
PACKAGES: tuple[str, ...] = ("fmu_common", "plant", "controllers")

OPT_LEVEL = "3"
# After mypyc's flags (the last flag wins): bit-identical results (module docstring).
EXTRA_CFLAGS: tuple[str, ...] = ("-ffp-contract=off", "-fno-fast-math", "-g0")

RUNTIME_CHOICES = ("compiled", "python")
# The extension-module file name ending of this interpreter (".cpython-311-x86_64-linux-gnu.so").
EXTENSION_SUFFIX = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
# How many trees fmus/.compiled keeps (the newest): a few source versions back.
KEEP_TREES = 4


class CompileUnavailable(RuntimeError):
    """The runtime cannot be compiled here; the message is one line saying why
    (mypy missing, no C compiler, a mypy or compiler error with its first line)."""


def mypy_version() -> str | None:
    """The installed mypy's version (mypyc ships with it), or None."""
    try:
        return importlib.metadata.version("mypy")
    except importlib.metadata.PackageNotFoundError:
        return None


def c_compiler() -> list[str]:
    """The C compiler setuptools uses for extensions: ``$CC``, else the interpreter's ``CC``."""
    return (os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc").split()


def compiler_version() -> str:
    """First line of ``<compiler> --version`` (part of the fingerprint)."""
    cc = c_compiler()
    if shutil.which(cc[0]) is None:
        raise CompileUnavailable(f"no C compiler: '{cc[0]}' is not on the PATH (install gcc, "
                                 "or set CC)")
    done = subprocess.run([*cc, "--version"], capture_output=True, text=True)
    return (done.stdout.strip().splitlines() or [""])[0]


def flags_text() -> str:
    """Every flag that reaches the compiler: the interpreter's ``CFLAGS``, ``$CFLAGS``,
    mypyc's optimization level and :data:`EXTRA_CFLAGS` (recorded in the tree)."""
    return " ".join([sysconfig.get_config_var("CFLAGS") or "", os.environ.get("CFLAGS", ""),
                     f"mypyc opt_level={OPT_LEVEL}", *EXTRA_CFLAGS]).strip()


def fingerprint() -> str:
    """What the compiled tree depends on (the cache key and part of the FMUs' build hash).

    The sources of the run-time packages, the compiled modules, mypy's
    version, the flags and the interpreter.  Like the binary's
    (``tooling.native.fingerprint``) it leaves out the compiler itself, so
    up-to-date FMUs need no compiler (``BUILD.json`` records which one
    compiled a tree).

    Raises
    ------
    CompileUnavailable
        mypy is missing.
    """
    version = mypy_version()
    if version is None:
        raise CompileUnavailable("mypy is not installed (python -m pip install -r "
                                 "requirements.txt installs the pinned mypy, whose mypyc "
                                 "compiles the runtime)")
    from fmu_common import bundle     # here, not at import: tooling leaves the runtime to the FMUs

    digest = hashlib.sha256()
    for part in (json.dumps(COMPILED_MODULES), version, flags_text(),
                 sys.version, EXTENSION_SUFFIX,
                 *(f"{p}={bundle.package_hash(ROOT / p)}" for p in PACKAGES)):
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()


def group_name(digest: str) -> str:
    """mypyc's shared-library name for a tree (``<group>__mypyc`` is the module name)."""
    return f"hsv_runtime_{digest[:16]}"


# Run in a child interpreter with the tree as its working folder: setuptools
# and mypy keep process-wide state, and a failed compile must not take the
# build down.  argv: JSON of modules, group, C folder, object folder, flags.
_COMPILE = r"""
import json, sys
from setuptools import setup
from mypyc.build import mypycify
modules, group, c_dir, build_temp, flags, opt = json.loads(sys.argv[1])
extensions = mypycify(modules, opt_level=opt, target_dir=c_dir, group_name=group)
for ext in extensions:
    ext.extra_compile_args = list(ext.extra_compile_args) + flags
setup(name=group, ext_modules=extensions, script_name="setup.py",
      script_args=["-q", "build_ext", "--build-lib", ".", "--build-temp", build_temp])
"""


def _without_run_path(command: str) -> str:
    """A link command without ``-Wl,-rpath,...``, ``-Wl,-R...`` and ``-L<dir>`` options."""
    kept = [w for w in command.split()
            if not (w.startswith(("-Wl,-rpath", "-Wl,-R", "-Wl,--enable-new-dtags")) or w.startswith("-L"))]
    return " ".join(kept)


def _copy_sources(dest: Path) -> None:
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            target = dest / path.relative_to(ROOT)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, target)


def extension_files(tree: Path) -> list[Path]:
    """The extension modules of a compiled tree, relative to it (the shared library first)."""
    tree = Path(tree)
    found = sorted(p.relative_to(tree) for p in tree.rglob(f"*{EXTENSION_SUFFIX}"))
    return sorted(found, key=lambda p: (len(p.parts) > 1, str(p)))


def compiled_tree(log=print) -> Path:
    """The compiled runtime tree for the current sources: cached, else compiled (20-40 s).

    Parameters
    ----------
    log : callable
        Receives one line when a compile starts and when it ends.

    Returns
    -------
    Path
        ``fmus/.compiled/<fingerprint[:16]>/`` holding ``fmu_common/``,
        ``plant/``, ``controllers/`` with the extensions beside the sources,
        the shared library, and ``BUILD.json`` (mypy version, compiler,
        flags, modules, seconds the compile took).

    Raises
    ------
    CompileUnavailable
        No mypy, no C compiler, or the compile failed (the first error line:
        a mypy type error names file and line).
    """
    digest = fingerprint()
    target = TREE_DIR / digest[:16]
    if (target / "BUILD.json").is_file():
        return target
    import time

    compiler = compiler_version()          # CompileUnavailable without one
    log(f"compiled runtime: compiling {len(COMPILED_MODULES)} modules with mypyc "
        f"(mypy {mypy_version()}) ...")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="hsv-mypyc-") as tmp:
        tree = Path(tmp) / "tree"
        _copy_sources(tree)
        env = dict(os.environ, MYPY_CACHE_DIR=str(Path(tmp) / "mypy-cache"))
        env.pop("PYTHONPATH", None)     # mypy must see the tree's packages only
        # The extensions leave this machine inside the FMUs: no run path of
        # this interpreter (pyenv's LDSHARED carries -Wl,-rpath,<prefix>/lib)
        # and, with -g0 above, no debug information naming the build folders.
        env["LDSHARED"] = _without_run_path(sysconfig.get_config_var("LDSHARED") or "cc -shared")
        arguments = json.dumps([list(COMPILED_MODULES), group_name(digest), str(Path(tmp) / "c"),
                                str(Path(tmp) / "obj"), list(EXTRA_CFLAGS), OPT_LEVEL])
        done = subprocess.run([sys.executable, "-c", _COMPILE, arguments], cwd=tree, env=env,
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise CompileUnavailable(f"mypyc failed: {first_error(done.stdout + done.stderr)}")
        missing = [m for m in COMPILED_MODULES
                   if not (tree / (m[:-3] + EXTENSION_SUFFIX)).is_file()]
        if missing:
            raise CompileUnavailable(f"mypyc produced no extension for {', '.join(missing)}")
        shutil.rmtree(tree / "build", ignore_errors=True)
        record = {"mypy": mypy_version(), "compiler": compiler, "flags": flags_text(),
                  "python": sys.version, "modules": list(COMPILED_MODULES),
                  "shared_library": group_name(digest) + "__mypyc",
                  "seconds": round(time.perf_counter() - t0, 1)}
        (tree / "BUILD.json").write_text(json.dumps(record, indent=1) + "\n")
        TREE_DIR.mkdir(parents=True, exist_ok=True)
        staging = TREE_DIR / f".{digest[:16]}.{os.getpid()}"
        shutil.rmtree(staging, ignore_errors=True)
        shutil.copytree(tree, staging)
    try:
        os.replace(staging, target)
    except OSError:          # another process finished the same tree first: keep it
        shutil.rmtree(staging, ignore_errors=True)
        if not (target / "BUILD.json").is_file():
            raise
    _prune(keep=target)
    shown = target.relative_to(ROOT) if target.is_relative_to(ROOT) else target
    log(f"compiled runtime: {shown} in {time.perf_counter() - t0:.0f} s")
    return target


def _prune(keep: Path) -> None:
    """Keep the newest :data:`KEEP_TREES` trees (the one just built among them)."""
    trees = sorted((p for p in TREE_DIR.iterdir() if p.is_dir() and not p.name.startswith(".")),
                   key=lambda p: p.stat().st_mtime, reverse=True)
    for old in trees[KEEP_TREES:]:
        if old != keep:
            shutil.rmtree(old, ignore_errors=True)


def stale_extensions(root: Path = ROOT) -> list[Path]:
    """Extension modules inside the source tree's run-time packages (none should exist:
    one beside a ``.py`` would shadow it, in the source tree and in every FMU built from it)."""
    found = []
    for package in PACKAGES:
        found += [p for p in (Path(root) / package).rglob("*.so") if "__pycache__" not in p.parts]
    return sorted(found)


def runtime_of(module) -> str:
    """``compiled`` when ``module`` was loaded from an extension module, else ``python``."""
    return "compiled" if str(getattr(module, "__file__", "")).endswith(EXTENSION_SUFFIX) \
        else "python"
