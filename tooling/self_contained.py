"""Self-contained FMUs: the default FMUs plus the CPython that runs them.

``python build.py build --self-contained`` writes ``fmus/self-contained/``:
each FMU of ``fmus/`` with, under ``resources/python/``, the build's
interpreter as the binary expects a Python home (``docs/fmi-notes.md``):

* ``lib/libpython3.X.so.1.0``, stripped, its run path replaced by ``$ORIGIN``
  and its configure-time prefix anonymous (no folder of this machine);
* ``lib/python3X.zip``: the standard-library modules the FMU's runtime
  imports (traced by running the FMU's Python side in a child interpreter,
  closed over their own imports, plus the ``encodings`` package and what an
  error's traceback needs), as bytecode of this interpreter;
* ``lib/python3.X/lib-dynload/``: the extension modules among them, only
  those that need nothing but glibc's own libraries and zlib;

and ``python=python/lib/libpython3.X.so.1.0`` in ``resources/fmi2_python.txt``.
On a machine with no Python the binary loads that library; in a host that
runs a Python already (3.9+), the host's is used as for any FMU.  The system
SSP of these FMUs is ``fmus/self-contained/<system>.ssp``.

The bundled interpreter needs the glibc its build was linked against
(:func:`tooling.native.glibc_floor` of the library), not the binary's 2.17.
"""

from __future__ import annotations

import io
import json
import os
import py_compile
import shutil
import struct
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

from tooling import native

ROOT = Path(__file__).resolve().parent.parent
SUBDIR = "self-contained"
PREFIX = "resources/python"
# Imported only when something goes wrong (a traceback with its source lines),
# or by codecs looked up by name: bundled whatever the trace saw.
ERROR_PATH_MODULES = ("traceback", "linecache", "tokenize", "token", "encodings")
# hashlib's own implementations, which it imports when OpenSSL's _hashlib is
# left out (it links libcrypto): the names of 3.9-3.13 (3.12 merged _sha2).
HASH_FALLBACKS = ("_md5", "_sha1", "_sha256", "_sha512", "_sha2", "_sha3", "_blake2")
# The libraries a bundled extension module may need: glibc's own, and zlib,
# which every Linux base system has (Debian's zlib1g is of required priority)
# and binascii links (base64, zipfile and the FMU state's bytes need it).
SYSTEM_LIBRARIES = frozenset({"libc.so.6", "libm.so.6", "libpthread.so.0", "libdl.so.2", "librt.so.1",
                              "libutil.so.1", "ld-linux-x86-64.so.2", "libz.so.1"})
# What the FMU itself carries (not the standard library's).
OWN_PACKAGES = ("fmu_common", "plant", "controllers", "pythonfmu")


class SelfContainedError(RuntimeError):
    """A self-contained FMU cannot be built here (one line naming what is missing)."""


def libpython() -> Path:
    """The shared libpython of this interpreter."""
    libdir, soname = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    path = Path(libdir or "") / (soname or "")
    if not (soname and path.is_file() and ".so" in path.name):
        raise SelfContainedError(
            f"this Python ({sys.executable}) has no shared libpython ({path}): a self-contained FMU "
            "carries one; use a Python built with --enable-shared (pyenv: "
            "PYTHON_CONFIGURE_OPTS=--enable-shared)")
    return path.resolve()


def _needed(path: Path) -> list[str]:
    done = subprocess.run(["objdump", "-p", str(path)], capture_output=True, text=True)
    return [line.split()[1] for line in done.stdout.splitlines() if line.strip().startswith("NEEDED")]


def replace_run_path(data: bytes) -> bytes:
    """An ELF64 shared object with every DT_RPATH / DT_RUNPATH string replaced
    by ``$ORIGIN`` (padded with NULs): no folder of the build machine."""
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise SelfContainedError("not a little-endian ELF64 file")
    out = bytearray(data)
    phoff, = struct.unpack_from("<Q", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    loads, dynamic = [], None
    for i in range(phnum):
        p_type, _, p_offset, p_vaddr, _, p_filesz, _, _ = struct.unpack_from("<IIQQQQQQ", data,
                                                                            phoff + i * phentsize)
        if p_type == 1:
            loads.append((p_vaddr, p_offset, p_filesz))
        elif p_type == 2:
            dynamic = (p_offset, p_filesz)
    if dynamic is None:
        return data
    entries = [struct.unpack_from("<qQ", data, dynamic[0] + 16 * i) for i in range(dynamic[1] // 16)]
    strtab = next((v for tag, v in entries if tag == 5), None)
    if strtab is None:
        return data
    base = next(off + strtab - vaddr for vaddr, off, size in loads if vaddr <= strtab < vaddr + size)
    for tag, value in entries:
        if tag in (15, 29):          # DT_RPATH, DT_RUNPATH
            start = base + value
            end = data.index(b"\0", start)
            replacement = b"$ORIGIN"[:end - start]
            out[start:end] = replacement + b"\0" * (end - start - len(replacement))
    return bytes(out)


def replace_build_prefix(data: bytes) -> bytes:
    """``data`` with the interpreter's configure-time prefixes (compiled into
    libpython as the fallback ``sys.prefix``, unused once the binary sets the
    home) made anonymous: every folder but the last becomes ``/usr/local/___``
    of the same length.  The last folder and the length stay, because the
    linker shares a string's tail with others (``3.11.7``, the version
    string ``Py_GetVersion`` returns, is the tail of ``<pyenv>/3.11.7``)."""
    for prefix in {sysconfig.get_config_var("prefix"), sysconfig.get_config_var("exec_prefix")}:
        if not prefix or prefix in ("/usr", "/usr/local") or "/" not in prefix.strip("/"):
            continue
        head, _, tail = prefix.rstrip("/").rpartition("/")
        filler = ("/usr/local/" + "_" * len(head))[:len(head)]
        data = data.replace(f"{head}/{tail}\0".encode(), f"{filler}/{tail}\0".encode())
    return data


def _stripped(path: Path) -> bytes:
    """``path`` stripped of symbols it does not export (when ``strip`` is here)."""
    if not shutil.which("strip"):
        return path.read_bytes()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / path.name
        done = subprocess.run(["strip", "--strip-unneeded", "-o", str(out), str(path)],
                              capture_output=True, text=True)
        return out.read_bytes() if done.returncode == 0 else path.read_bytes()


_TRACE = r"""
import sys
resources, guid = sys.argv[1], sys.argv[2]
path = resources + "/fmi2_python_bootstrap.py"
ns = {"__name__": "fmi2_python_bootstrap", "__file__": path, "STARTED_BY_BINARY": True}
exec(compile(open(path, encoding="utf-8").read(), path, "exec"), ns)
slave, error_class, codes, categories = ns["instantiate"](resources, "trace", guid, False, True)
slave.setup_experiment(0.0, None, None)
slave.enter_initialization_mode()
slave.exit_initialization_mode()
refs = list(range(len(codes)))
reals = [r for r in refs if codes[r] == "R"]
for i in range(3):
    slave.do_step(0.01 * i, 0.01)
    slave.get_real(reals)
state = slave._get_fmu_state()
slave._set_fmu_state(slave._fmu_state_from_bytes(slave._fmu_state_to_bytes(state)))
try:
    slave.set_real(reals[:1], [float("nan")])
except error_class:
    pass
try:
    raise ValueError("trace")
except ValueError as exc:
    ns["format_exception"](type(exc), exc, exc.__traceback__)
slave.terminate()
ns["flush"]()
out = {}
for name, module in sorted(sys.modules.items()):
    spec = getattr(module, "__spec__", None)
    out[name] = getattr(spec, "origin", None) if spec is not None else None
sys.stdout.write("\n@@MODULES@@" + __import__("json").dumps(out))
"""

_CLOSE = r"""
import importlib, json, sys
for name in json.loads(sys.argv[1]):
    try:
        importlib.import_module(name)
    except ImportError:
        pass
out = {}
for name, module in sorted(sys.modules.items()):
    spec = getattr(module, "__spec__", None)
    out[name] = getattr(spec, "origin", None) if spec is not None else None
sys.stdout.write("\n@@MODULES@@" + json.dumps(out))
"""


def _child_modules(script: str, *args: str) -> dict[str, str | None]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    done = subprocess.run([sys.executable, "-I", "-c", script, *args], capture_output=True,
                          text=True, env=env, cwd=tempfile.gettempdir())
    marker = done.stdout.rfind("@@MODULES@@")
    if done.returncode != 0 or marker < 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise SelfContainedError(f"tracing the FMU's imports failed: {last}")
    return json.loads(done.stdout[marker + len("@@MODULES@@"):])


def stdlib_modules(fmus) -> dict[str, str | None]:
    """The standard-library modules the FMUs' Python side imports, closed over
    their own imports: ``{name: origin}`` (a file, ``built-in`` or ``frozen``)."""
    names: set[str] = set(ERROR_PATH_MODULES) | set(HASH_FALLBACKS)
    with tempfile.TemporaryDirectory(prefix="hsv-trace-") as tmp:
        for fmu in fmus:
            folder = Path(tmp) / Path(fmu).stem
            with zipfile.ZipFile(fmu) as zf:
                zf.extractall(folder)
                guid = native.record_guid(zf.read(f"resources/{native.RECORD}").decode())
            traced = _child_modules(_TRACE, str(folder / "resources"), guid)
            names.update(n for n, origin in traced.items() if not _own(n, origin, tmp))
    closed = _child_modules(_CLOSE, json.dumps(sorted(names)))
    return {n: o for n, o in closed.items() if not _own(n, o, None) and n != "__main__"}


def _own(name: str, origin, tmp) -> bool:
    top = name.split(".")[0]
    return (top in OWN_PACKAGES or top.startswith(("hsv_", "fmi2_python")) or name == "__main__"
            or (tmp is not None and isinstance(origin, str) and origin.startswith(tmp)))


def python_files(modules: dict[str, str | None]) -> dict[str, bytes]:
    """The ``resources/python/`` entries for this interpreter and ``modules``.

    Extension modules that link a library outside glibc are left out and
    listed in ``resources/python/SKIPPED.txt`` (the standard library imports
    them only where available); the tests run every FMU without them.

    Raises
    ------
    SelfContainedError
        No shared libpython.
    """
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    tag = version.replace(".", "")
    stdlib = Path(sysconfig.get_paths()["stdlib"]).resolve()
    dynload = stdlib / "lib-dynload"
    lib = libpython()
    entries = {f"{PREFIX}/lib/{lib.name}": replace_build_prefix(replace_run_path(_stripped(lib)))}
    archive = io.BytesIO()
    skipped: dict[str, list[str]] = {}
    # Stored, not deflated: zipimport then needs no zlib (an extension module
    # that links libz); the FMU archive around it is deflated anyway.
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_STORED) as zf, \
            tempfile.TemporaryDirectory() as tmp:
        for name, origin in sorted(modules.items()):
            source = _source_of(name, origin, stdlib)
            if source is not None:
                relative = source.relative_to(stdlib)
                pyc = Path(tmp) / "m.pyc"
                py_compile.compile(str(source), cfile=str(pyc), dfile=relative.as_posix(),
                                   doraise=True, invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
                zf.writestr(relative.with_suffix(".pyc").as_posix(), pyc.read_bytes())
            elif isinstance(origin, str) and Path(origin).parent.resolve() == dynload:
                extension = Path(origin)
                foreign = [n for n in _needed(extension) if n not in SYSTEM_LIBRARIES]
                if foreign:  # imported where available only (bz2 by shutil, zlib, ...)
                    skipped[name] = foreign
                    continue
                entries[f"{PREFIX}/lib/python{version}/lib-dynload/{extension.name}"] = \
                    replace_run_path(_stripped(extension))
    entries[f"{PREFIX}/lib/python{tag}.zip"] = archive.getvalue()
    if skipped:
        entries[f"{PREFIX}/SKIPPED.txt"] = "".join(
            f"{name}: needs {', '.join(libs)}\n" for name, libs in sorted(skipped.items())).encode()
    return entries


def _source_of(name: str, origin, stdlib: Path) -> Path | None:
    """The ``.py`` of a pure-Python (or frozen) standard-library module, else None."""
    if origin == "frozen":
        parts = name.split(".")
        for candidate in (stdlib.joinpath(*parts).with_suffix(".py"), stdlib.joinpath(*parts, "__init__.py")):
            if candidate.is_file():
                return candidate
        return None
    if isinstance(origin, str) and origin.endswith(".py"):
        path = Path(origin).resolve()
        if path.is_relative_to(stdlib) and "site-packages" not in path.parts:
            return path
    return None


def build(fmus, dest_dir: Path, log=print) -> list[Path]:
    """Write the self-contained copy of each FMU of ``fmus`` into ``dest_dir``.

    Returns
    -------
    list of Path
    """
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    python = python_files(stdlib_modules(fmus))
    relative = next(n for n in python if n.startswith(f"{PREFIX}/lib/libpython"))
    written = []
    for fmu in fmus:
        with zipfile.ZipFile(fmu) as zf:
            entries = {info.filename: zf.read(info) for info in zf.infolist()}
        record = entries[f"resources/{native.RECORD}"].decode()
        record = "".join(line + "\n" for line in record.splitlines() if not line.startswith("python="))
        entries[f"resources/{native.RECORD}"] = (
            record + f"python={relative[len('resources/'):]}\n").encode()
        entries.update(python)
        target = dest_dir / Path(fmu).name
        native.write_archive(target, entries)
        written.append(target)
        log(f"{Path(fmu).stem}: self-contained {target.relative_to(ROOT) if target.is_relative_to(ROOT) else target} "
            f"({target.stat().st_size / 1e6:.1f} MB, Python {version})")
    return written


def build_system(fmus, log=print) -> list[Path]:
    """:func:`build` into ``fmus/self-contained/``, then the system SSP of those FMUs."""
    from interop import ssp

    dest = Path(fmus[0]).parent / SUBDIR
    written = build(fmus, dest, log=log)
    target = ssp.write_scenario_ssp(ssp.ssp_path(dest), dest)
    log(f"SSP: wrote {target.relative_to(ROOT) if target.is_relative_to(ROOT) else target}")
    return written
