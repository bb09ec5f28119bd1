"""What the project's FMI binary (``fmi2_python.c``) runs in Python.

The build copies this file into each FMU as
``resources/fmi2_python_bootstrap.py``; the binary executes it once per
loaded copy of the library, outside any package, and then calls
:func:`instantiate` for every ``fmi2Instantiate`` and ``fmi2Reset``.  It uses
only the standard library until the FMU's own packages are in place.

Load order, by construction.  Every FMU bundles the whole
runtime (``fmu_common``, ``plant``, ``controllers``) and its manifest
``resources/bundle.json`` (a hash per package).  All FMUs in a process share
one interpreter and so one ``sys.modules``; for each bundled package
:func:`_attach_runtime`

* imports it from this FMU's copy when it is not loaded yet, and tags it
  with the manifest's hash;
* when it is loaded with the same hash (same build), makes this FMU's live
  copy one of the places its submodules are found: ``__path__`` becomes the
  folders that still exist followed by this FMU's folder.  A first FMU whose
  extraction folder was deleted, or that imported only part of a package,
  can therefore never make a later FMU fail;
* when it is loaded with another hash (another build of the project, or a
  changed source tree), the FMU is refused with a message naming the
  package: two builds cannot share one ``sys.modules``;
* compiled or interpreted for the whole process (:func:`_runtime_mode`):
  once any of the FMU's compiled modules is loaded interpreted (a host that
  imported the sources), every module comes from the ``.py`` files.

The FMU's adapter script (``resources/<module>.py``, ``module=`` of the
build's record ``resources/fmi2_python.txt``) is imported under its own name
when that name is free or holds the same file, else under a name carrying
the file's hash, so a rebuilt adapter is never replaced by a
stale one.  ``sys.path`` is extended only while a module is imported (no
growth per instance).  Nothing here needs a package outside the standard
library and the FMU's resources (pythonfmu's pure-Python part included).

Which runtime runs: the compiled extension modules an FMU may bundle
(``*.cpython-3XY-<platform>.so`` beside the sources) are imported by Python's
own finder only where their tag matches the interpreter; anywhere else the
sources beside them run, with the same results.  :func:`runtime_line` says
which, and why, in the FMU's log.
"""

import hashlib
import json
import os
import sys
import traceback

NONE = None
KEYBOARD_INTERRUPT = KeyboardInterrupt  # the binary hands it back to the host (PyErr_SetInterrupt)
# Set by the binary before this file runs: True when it started the interpreter.
STARTED_BY_BINARY = globals().get("STARTED_BY_BINARY", False)
RECORD = "fmi2_python.txt"
MANIFEST = "bundle.json"
_TYPE_CODES = {"Real": "R", "Integer": "I", "Boolean": "B", "String": "S"}

# Shared by every FMU (every copy of the binary) in the process; kept on the
# sys module rather than in sys.modules, which lists imports.
_registry = getattr(sys, "_fmi2_python_registry", None)
if _registry is None:
    import threading
    import types
    _registry = types.SimpleNamespace(
        classes={},          # (resources, script hash) -> (class, error class)
        # instantiations in several host threads at once: one loads a
        # module while the others wait (imports release the GIL)
        lock=threading.RLock())
    sys._fmi2_python_registry = _registry


def read_record(resources):
    """The build's record ``resources/fmi2_python.txt`` as ``{key: [values]}``."""
    record = {}
    with open(os.path.join(resources, RECORD), encoding="utf-8") as f:
        for line in f:
            key, sep, value = line.rstrip("\n").partition("=")
            if sep:
                record.setdefault(key, []).append(value)
    return record


def _file_hash(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _add_bundled_python(resources, record):
    # A self-contained FMU's standard library (zipped) and extension modules,
    # for the interpreter it carries: the first FMU that started it may have
    # been unloaded and its folder deleted since, so each FMU of the same
    # Python version adds its own copy.
    bundled = record.get("python", [None])[0]
    if not bundled or not STARTED_BY_BINARY:  # a host's own interpreter keeps its sys.path
        return
    lib = os.path.dirname(os.path.join(resources, bundled))
    tag = f"{sys.version_info.major}{sys.version_info.minor}"
    for folder in (os.path.join(lib, f"python{tag}.zip"),
                   os.path.join(lib, f"python{sys.version_info.major}.{sys.version_info.minor}",
                                "lib-dynload")):
        if os.path.exists(folder) and folder not in sys.path:
            sys.path.append(folder)


def runtime_line(resources):
    """One line: which runtime this FMU runs in this interpreter, and why."""
    import importlib.machinery

    version = sys.version.split()[0]
    if _is_extension(sys.modules.get("plant.model")):
        return f"runtime: compiled (mypyc extensions) in Python {version}"
    bundled = [n for package in ("plant", "controllers")
               if os.path.isdir(os.path.join(resources, package))
               for n in os.listdir(os.path.join(resources, package)) if n.endswith(".so")]
    if not bundled:
        return f"runtime: Python sources in Python {version} (this FMU bundles no compiled runtime)"
    if _bundled_extensions(resources, ("plant", "controllers"))[0]:
        return (f"runtime: Python sources in Python {version} (this process had the runtime's "
                "modules interpreted already, and compiled and interpreted classes cannot mix)")
    tags = sorted({n.split(".")[-2] for n in bundled if n.count(".") >= 2})
    return (f"runtime: Python sources in Python {version} (the bundled compiled runtime is for "
            f"{', '.join(tags)}; this interpreter loads {importlib.machinery.EXTENSION_SUFFIXES[0]})")


class _OnPath:
    """``resources`` first on ``sys.path`` while a block runs, then removed."""

    def __init__(self, folder):
        self.folder = folder

    def __enter__(self):
        sys.path.insert(0, self.folder)

    def __exit__(self, *exc):
        try:
            sys.path.remove(self.folder)
        except ValueError:
            pass


class _NeverRaised(Exception):
    """The error class of a slave that declares none."""


class RuntimeMismatch(Exception):
    """A bundled package is loaded in this process from another build."""


def _bundled_extensions(resources, packages):
    """The extension modules of this FMU that this interpreter would load: the
    dotted names under ``resources/<package>`` and the top-level ones (mypyc's
    shared library)."""
    import importlib.machinery

    suffixes = importlib.machinery.EXTENSION_SUFFIXES   # longest first: the first match names it

    def names(folder):
        for entry in os.listdir(folder):
            for suffix in suffixes:
                if entry.endswith(suffix):
                    if entry[:-len(suffix)].isidentifier():   # not another interpreter's build
                        yield entry[:-len(suffix)]
                    break

    modules = set()
    for package in packages:
        for folder, dirs, _ in os.walk(os.path.join(resources, package)):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            prefix = os.path.relpath(folder, resources).replace(os.sep, ".")
            modules.update(f"{prefix}.{name}" for name in names(folder))
    return modules, set(names(resources))


def _is_extension(module):
    import importlib.machinery

    return str(getattr(module, "__file__", None) or "").endswith(
        tuple(importlib.machinery.EXTENSION_SUFFIXES))


def _interpreted_here(name, fresh):
    """Whether module ``name`` is loaded, or would be imported, interpreted in this
    process (before this FMU's folder joins its package)."""
    import importlib.machinery

    if name in sys.modules:
        return not _is_extension(sys.modules[name])
    parent = sys.modules.get(name.rpartition(".")[0])
    if name.partition(".")[0] in fresh or parent is None:
        return False
    spec = importlib.machinery.PathFinder.find_spec(
        name, [p for p in getattr(parent, "__path__", []) if os.path.isdir(p)])
    return spec is not None and not isinstance(spec.loader, importlib.machinery.ExtensionFileLoader)


# Compiled modules that hand no object of theirs to code that checks its class
# (plain functions of plain values; the StepKernel, used by its own methods
# and the interpreted adapter only): compiled or interpreted, beside either
# kind of the others, they do not decide the mode.
CLASS_FREE = frozenset({"fmu_common.step_kernel"})


def _runtime_mode(resources, manifest, fresh):
    """``"compiled"`` or ``"python"``: how this FMU's runtime is loaded, so that no
    process ever mixes compiled and interpreted classes of one module.

    mypyc's code checks the exact class of its arguments, and a module of its
    group replaces an interpreted one in ``sys.modules`` when it is imported:
    interpreted modules loaded before (the host's ``plant.hsv_plant_fmu``)
    would hand their classes to compiled code.  So: compiled when nothing of
    the runtime is loaded yet, or it is loaded compiled; interpreted as soon as
    one of this FMU's compiled modules is loaded (or would be found)
    interpreted; a process holding both is refused.
    """
    compiled, shared = _bundled_extensions(resources, manifest)
    compiled -= CLASS_FREE
    native = sorted(n for n in sys.modules if n.partition(".")[0] in manifest
                    and n not in CLASS_FREE and _is_extension(sys.modules[n]))
    interpreted = sorted(n for n in compiled if _interpreted_here(n, fresh))
    if native and interpreted:
        raise RuntimeMismatch(
            f"module '{native[0]}' is loaded compiled and '{interpreted[0]}' interpreted in this "
            "process: compiled and interpreted classes of the runtime cannot be mixed; load the "
            "FMUs before importing the runtime's modules from another place")
    if interpreted:
        return "python"
    if native and fresh and not shared & set(sys.modules):
        raise RuntimeMismatch(
            f"module '{native[0]}' is loaded from another compiled runtime than the one bundled "
            f"in this FMU ({resources}), and packages {', '.join(fresh)} are not loaded yet: "
            "they cannot be joined to it; rebuild the FMUs together (python build.py build)")
    return "compiled" if native or compiled else "python"


def _sources_only(resources, packages):
    """Make every folder of this FMU's packages import its ``.py`` files, never the
    extension modules beside them (a finder per folder in ``sys.path_importer_cache``,
    which the import system consults before creating its own)."""
    import importlib.machinery as m

    for package in packages:
        for folder, dirs, _ in os.walk(os.path.join(resources, package)):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            sys.path_importer_cache[folder] = m.FileFinder(
                folder, (m.SourceFileLoader, m.SOURCE_SUFFIXES),
                (m.SourcelessFileLoader, m.BYTECODE_SUFFIXES))


def _attach_runtime(resources, manifest):
    import importlib

    # Packages not loaded yet come from this FMU's copy (importing one may
    # import the others: all of them are on the path while it runs),
    # compiled or interpreted as _runtime_mode decides for the whole process.
    fresh = [package for package in manifest if package not in sys.modules]
    mode = _runtime_mode(resources, manifest, fresh)
    if mode == "python":
        _sources_only(resources, manifest)
    with _OnPath(resources):
        for package in fresh:
            importlib.import_module(package)
    for package in fresh:
        sys.modules[package].__bundle_hash__ = manifest[package]
    for package, digest in manifest.items():
        if package in fresh:
            continue
        folder = os.path.join(resources, package)
        module = sys.modules[package]
        loaded = getattr(module, "__bundle_hash__", None)
        paths = [p for p in list(getattr(module, "__path__", [])) if os.path.isdir(p)]
        if loaded is None and paths:
            # imported by the host (a source tree): compare its files
            from fmu_common import bundle
            loaded = bundle.package_hash(paths[0])
            module.__bundle_hash__ = loaded
        if loaded != digest:
            origin = paths[0] if paths else "a folder that no longer exists"
            raise RuntimeMismatch(
                f"package '{package}' already loaded in this process (from {origin}) "
                f"differs from the one bundled in this FMU ({folder}): FMUs share one "
                "interpreter, so FMUs from different builds of this project cannot run in one "
                "process; rebuild them together (python build.py build)")
        # Same code: folders that still exist first (a source tree the host
        # imported stays in charge), then this FMU's live copy; deleted
        # extraction folders are dropped.
        module.__path__[:] = paths + ([folder] if folder not in paths else [])
    if mode == "compiled":
        _class_free_compiled(resources, manifest)


def _class_free_compiled(resources, manifest):
    """The :data:`CLASS_FREE` modules not loaded yet, from this FMU's extensions.

    A package the host imported from elsewhere (a source tree) finds its
    submodules there first: ``fmu_common.step_kernel`` would be its ``.py``,
    and every FMU step of the process would run the kernel interpreted
    beside the compiled models.  A class-free module mixes with either kind,
    so in a compiled process it is loaded from this FMU's extension module
    when this interpreter loads it; else it is imported as any other.
    """
    import importlib.machinery as machinery
    import importlib.util

    extensions, _ = _bundled_extensions(resources, manifest)
    for name in sorted(CLASS_FREE & extensions):
        parent_name, _, leaf = name.rpartition(".")
        parent = sys.modules.get(parent_name)
        if name in sys.modules or parent is None:
            continue
        spec = machinery.PathFinder.find_spec(
            name, [os.path.join(resources, *parent_name.split("."))])
        if spec is None or not isinstance(spec.loader, machinery.ExtensionFileLoader):
            continue
        with _OnPath(resources):     # mypyc's shared library beside the packages
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
        setattr(parent, leaf, module)


def _load_class(resources):
    with _registry.lock:
        return _load_class_locked(resources)


def _load_class_locked(resources):
    import importlib.util

    record = read_record(resources)
    _add_bundled_python(resources, record)
    module_name = record["module"][0]
    class_name = record["class"][0]
    script = os.path.join(resources, module_name + ".py")
    key = (resources, _file_hash(script))
    if key in _registry.classes:
        return _registry.classes[key]
    manifest_path = os.path.join(resources, MANIFEST)
    if os.path.exists(manifest_path):  # FMUs of this project; any other pythonfmu slave has none
        with open(manifest_path, encoding="utf-8") as f:
            _attach_runtime(resources, json.load(f))
    loaded = sys.modules.get(module_name)
    if loaded is not None and getattr(loaded, "__fmu_script_hash__", None) == key[1]:
        module = loaded
    else:
        name = module_name if loaded is None else f"{module_name}__{key[1][:12]}"
        spec = importlib.util.spec_from_file_location(name, script)
        module = importlib.util.module_from_spec(spec)
        module.__fmu_script_hash__ = key[1]
        sys.modules[name] = module
        try:
            with _OnPath(resources):
                spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
    cls = getattr(module, class_name)
    if "error_class" in record:
        error_module, _, error_name = record["error_class"][0].partition(":")
        error_class = getattr(importlib.import_module(error_module), error_name)
    else:  # a slave without a refusal class of its own: every exception is fatal
        error_class = _NeverRaised
    # A resources folder is deleted when its FMU is unloaded (fmpy): keep
    # the cache from pinning old ones forever.
    for old in [k for k in _registry.classes if k[0] == resources or not os.path.isdir(k[0])]:
        del _registry.classes[old]
    _registry.classes[key] = (cls, error_class)
    return cls, error_class


class FmuUnavailable(RuntimeMismatch):
    """The FMU cannot run in this interpreter (a missing module, an old Python):
    fmi2Error at fmi2Instantiate, the cause in the first line."""


# The refusal of fmuType fmi2ModelExchange by a class that offers co-simulation only.
CO_SIMULATION_ONLY = ("fmi2Instantiate: this FMU supports co-simulation only "
                      "(fmuType fmi2ModelExchange refused)")


def instantiate(resources, instance_name, guid, visible, logging_on, model_exchange=False):
    """Create the FMU's slave object.

    ``model_exchange``: the host's fmuType is fmi2ModelExchange; accepted for
    a class whose ``model_exchange`` attribute is true
    (:class:`fmu_common.model_exchange.ModelExchangeFmu`), which is then told
    so (``binary_begin_model_exchange``); any other class is refused
    (:data:`CO_SIMULATION_ONLY`).

    Returns
    -------
    tuple
        ``(slave, error class, type codes, log categories)``: the type
        codes are one character per value reference (``R``, ``I``, ``B``,
        ``S``), so the binary can refuse a wrong reference without calling
        Python.

    Raises
    ------
    RuntimeMismatch
        Another build's packages are loaded, or the GUID is not this FMU's.
    FmuUnavailable
        The FMU's code cannot be loaded here: one line, the cause first
        (the traceback follows on further lines only with logging on).
    """
    check_guid(resources, guid)
    try:
        cls, error_class = _load_class(resources)
    except RuntimeMismatch:
        raise
    except Exception as exc:
        raise FmuUnavailable(_unavailable_line(exc, logging_on)) from None
    if model_exchange and not getattr(cls, "model_exchange", False):
        raise RuntimeMismatch(CO_SIMULATION_ONLY)
    slave = cls(instance_name=instance_name, resources=resources, visible=visible)
    slave._fmi2_native = True
    if model_exchange:
        slave.binary_begin_model_exchange()
    if os.path.exists(os.path.join(resources, MANIFEST)):  # the project's FMUs (their runtime)
        slave.log(runtime_line(resources), category="logAll")
    codes = "".join(_TYPE_CODES[type(var).__name__] for var in slave.vars.values())
    return slave, error_class, codes, tuple(slave.log_categories)


def _unavailable_line(exc, logging_on):
    version = sys.version.split()[0]
    if isinstance(exc, ModuleNotFoundError):
        line = (f"fmi2Instantiate: module '{exc.name}' not found in Python {version} "
                f"({sys.executable or sys.prefix}); what runs in this FMU needs only the standard "
                "library and its own resources, so a missing one means an incomplete Python "
                "installation or FMU")
    else:
        line = (f"fmi2Instantiate: the FMU's code did not load in Python {version}: "
                f"{type(exc).__name__}: {exc}")
    line = " ".join(line.split())  # one line, whatever the exception's text holds
    if logging_on:
        line += "\n" + format_exception(type(exc), exc, exc.__traceback__)
    return line


def check_guid(resources, guid):
    """Refuse a host's GUID that is not the one the build recorded."""
    recorded = read_record(resources).get("guid", [None])[0]
    if recorded is not None and guid != recorded:
        raise RuntimeMismatch(f"fmi2Instantiate: GUID {guid} is not this FMU's ({recorded}): "
                              "the modelDescription and the binary's resources disagree")


def format_exception(exc_type, value, tb):
    """The traceback of an unexpected exception, for the fmi2Fatal log line."""
    return "".join(traceback.format_exception(exc_type, value, tb)).rstrip()


def flush():
    """Flush Python's stdout and stderr (called when an instance is freed:
    an interpreter that is never finalized would lose buffered prints)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except Exception:
            pass
