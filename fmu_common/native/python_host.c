/*
 * python_host.c -- the Python this binary runs in: the Python API bound at run
 * time, finding a CPython 3.9+ when the host has none, starting it, and the
 * bootstrap (fmi2_python.h for the other files).
 *
 *   - Python host (fmpy, libcosimpy): Py_IsInitialized is found in the process
 *     (dlsym RTLD_DEFAULT) and returns true; the host's interpreter (any
 *     CPython 3.9+) is used and never finalized.
 *   - Any other host: a libpython 3.9+ is found at run time ("finding a
 *     Python" below: $HSV_FMU_PYTHON, the FMU's own Python when it carries
 *     one, the loader's libpython3.X, the usual prefixes), dlopen'ed with
 *     RTLD_NOW | RTLD_GLOBAL and started with PyConfig (home derived from
 *     where the library was found); the GIL is released after start-up.
 *     That interpreter is never finalized and libpython never dlclose'd.
 *   The build records no path of its machine: resources/fmi2_python.txt
 *   names only the adapter module and class, the GUID, the refusal class
 *   and, in a self-contained FMU, its Python relative to resources/.
 *
 * Protocol with Python: resources/fmi2_python_bootstrap.py (written by the
 * build from fmu_common/native/bootstrap.py) is executed once per loaded copy
 * of this library; its instantiate() returns the slave object (pythonfmu's
 * Fmi2Slave contract: setup_experiment, do_step, get_real, set_real, ...,
 * _get_fmu_state, _fmu_state_to_bytes, log_queue) plus the exception class
 * that means fmi2Error (fmu_common.base.FmuError) and the type code of every
 * value reference.  Lifetime and threads: see docs/fmi-notes.md.
 */
#include "fmi2_python.h"

#include <dirent.h>
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <stdarg.h>
#include <unistd.h>

#define RECORD_FILE "fmi2_python.txt"
#define BOOTSTRAP_FILE "fmi2_python_bootstrap.py" /* a copy of fmu_common/native/bootstrap.py */

#define DEFINE_POINTER(name) __typeof__(name) *p_##name;
PY_FUNCTIONS(DEFINE_POINTER)
#undef DEFINE_POINTER

/* Process-wide state of this copy of the library.  python_ready: the
 * pointers above are bound and an interpreter runs.  bootstrap_ns: the
 * globals of bootstrap.py, executed once per loaded copy (released never: the
 * interpreter may be gone when the library is unloaded at exit).  Guarded by
 * state_lock until python_ready. */
static pthread_mutex_t state_lock = PTHREAD_MUTEX_INITIALIZER;
static int python_ready = 0;
static int python_ours = 0;
static PyObject *bootstrap_ns = NULL;
PyObject *py_none = NULL;

/* ------------------------------------------------------------------ starting Python */
static char *read_file(const char *path, size_t *size) {
    FILE *f = fopen(path, "rb");
    char *data = NULL;
    long n;
    if (!f) return NULL;
    if (fseek(f, 0, SEEK_END) == 0 && (n = ftell(f)) >= 0 && fseek(f, 0, SEEK_SET) == 0) {
        data = malloc((size_t)n + 1);
        if (data && fread(data, 1, (size_t)n, f) != (size_t)n) {
            free(data);
            data = NULL;
        }
        if (data) {
            data[n] = '\0';
            if (size) *size = (size_t)n;
        }
    }
    fclose(f);
    return data;
}

/* The value of "key=" in the build's record (a fresh string), or NULL. */
static char *record_value(const char *record, const char *key) {
    size_t k = strlen(key);
    const char *line = record;
    while (line && *line) {
        const char *end = strchr(line, '\n');
        size_t len = end ? (size_t)(end - line) : strlen(line);
        if (len > k && strncmp(line, key, k) == 0 && line[k] == '=') {
            char *value = malloc(len - k);
            if (!value) return NULL;
            memcpy(value, line + k + 1, len - k - 1);
            value[len - k - 1] = '\0';
            return value;
        }
        line = end ? end + 1 : NULL;
    }
    return NULL;
}

/* ------------------------------------------------------------------ finding a Python (docs/fmi-notes.md) */
/* In a Python host (the process exports Py_IsInitialized) its interpreter is
 * used, whatever its version from 3.9 on.  Otherwise a libpython is looked
 * for in this order, and the first CPython 3.9+ whose standard library is
 * found beside it is loaded (RTLD_NOW | RTLD_GLOBAL) and started:
 *   1. $HSV_FMU_PYTHON: a libpython3.X.so* file, or a python3 executable
 *      (its real path's prefix holds the library); when set it must work;
 *   2. the Python a self-contained FMU carries (record key "python", a path
 *      inside resources/);
 *   3. libpython3.X.so.1.0 from the loader's own search (LD_LIBRARY_PATH,
 *      ld.so.cache), newest X first;
 *   4. the usual prefixes: /usr/local/lib, /usr/lib/x86_64-linux-gnu,
 *      /usr/lib64, /usr/lib, /opt/conda/lib, then $PYENV_ROOT (or
 *      ~/.pyenv)/versions/<each>, newest first.
 * The Python home is the nearest folder above the library that holds
 * lib/python3.X/os.py or lib/python3X.zip. */
#define PYTHON_SETTING "HSV_FMU_PYTHON"
#define OLDEST_MINOR 9
#define NEWEST_MINOR 40

typedef struct {
    char text[2048];
} Tried; /* what was tried, for the one-line refusal */

static void tried_add(Tried *t, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void tried_add(Tried *t, const char *fmt, ...) {
    size_t n = strlen(t->text);
    va_list args;
    if (n + 3 >= sizeof t->text) return;
    if (n) {
        strcpy(t->text + n, "; ");
        n += 2;
    }
    va_start(args, fmt);
    vsnprintf(t->text + n, sizeof t->text - n, fmt, args);
    va_end(args);
}

/* "3.12.1 (main, ...)" -> 3, 12; 0 if it does not start like a version. */
static int parse_version(const char *text, int *major, int *minor) {
    char *end;
    long a = strtol(text, &end, 10), b;
    if (end == text || *end != '.') return 0;
    text = end + 1;
    b = strtol(text, &end, 10);
    if (end == text) return 0;
    *major = (int)a;
    *minor = (int)b;
    return 1;
}

static int readable(const char *path) { return access(path, R_OK) == 0; }

/* The Python home of the library at `lib` (see above), into home[]. */
static int home_of(const char *lib, int minor, char *home, size_t size) {
    char dir[PATH_MAX], probe[PATH_MAX + 64];
    char *slash;
    int up;
    if (!realpath(lib, dir)) return 0;
    for (up = 0; up < 4; ++up) {
        slash = strrchr(dir, '/');
        if (!slash || slash == dir) return 0;
        *slash = '\0';
        snprintf(probe, sizeof probe, "%s/lib/python3.%d/os.py", dir, minor);
        if (!readable(probe)) snprintf(probe, sizeof probe, "%s/lib/python3%d.zip", dir, minor);
        if (readable(probe)) {
            if (strlen(dir) >= size) return 0;
            strcpy(home, dir);
            return 1;
        }
    }
    return 0;
}

/* A candidate library: loaded globally and kept when it is a CPython 3.9+
 * with its standard library; else closed and the reason added to `t`. */
static void *open_libpython(const char *path, Tried *t, int quiet_if_absent, char *home, size_t home_size) {
    void *handle = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    const char *(*version)(void);
    Dl_info info;
    int major = 0, minor = 0;
    if (!handle) {
        if (!quiet_if_absent) {
            const char *e = dlerror();
            tried_add(t, "%s: %s", path, e ? e : "cannot be loaded");
        }
        return NULL;
    }
    *(void **)&version = dlsym(handle, "Py_GetVersion");
    if (!version || !parse_version(version(), &major, &minor)) {
        tried_add(t, "%s is not a CPython library", path);
    } else if (major != 3 || minor < OLDEST_MINOR) {
        tried_add(t, "%s is Python %d.%d (3.%d or newer needed)", path, major, minor, OLDEST_MINOR);
    } else if (strstr(version(), "free-threading")) {
        tried_add(t, "%s is a free-threading build of Python 3.%d (not supported)", path, minor);
    } else if (!dladdr(*(void **)&version, &info) || !info.dli_fname ||
               !home_of(info.dli_fname, minor, home, home_size)) {
        tried_add(t, "%s (Python 3.%d): no standard library (lib/python3.%d/os.py) found above it", path, minor,
                  minor);
    } else {
        return handle;
    }
    dlclose(handle);
    return NULL;
}

/* libpython3.X.so.1.0 (or .so) in `dir`, newest X first. */
static void *open_in_folder(const char *dir, int only_minor, Tried *t, char *home, size_t home_size) {
    char path[PATH_MAX];
    int minor;
    void *handle;
    for (minor = NEWEST_MINOR; minor >= OLDEST_MINOR; --minor) {
        if (only_minor && minor != only_minor) continue;
        snprintf(path, sizeof path, "%s/libpython3.%d.so.1.0", dir, minor);
        if (!readable(path)) snprintf(path, sizeof path, "%s/libpython3.%d.so", dir, minor);
        if (readable(path) && (handle = open_libpython(path, t, 0, home, home_size))) return handle;
    }
    return NULL;
}

/* A python3 executable: its real path's prefix (a venv's python links to
 * its base interpreter) holds lib/, lib64/ or lib/<multiarch>/. */
static void *open_from_executable(const char *exe, Tried *t, char *home, size_t home_size) {
    static const char *const libdirs[] = {"lib", "lib64", "lib/x86_64-linux-gnu"};
    char real[PATH_MAX], dir[PATH_MAX + 32];
    char *slash, *name;
    int minor = 0, major, i;
    void *handle;
    if (!realpath(exe, real)) {
        tried_add(t, "%s: %s", exe, strerror(errno));
        return NULL;
    }
    name = strrchr(real, '/');
    if (name && strncmp(name + 1, "python", 6) == 0 && !parse_version(name + 7, &major, &minor)) minor = 0;
    if (minor && minor < OLDEST_MINOR) {
        tried_add(t, "%s is Python 3.%d (3.%d or newer needed)", exe, minor, OLDEST_MINOR);
        return NULL;
    }
    for (i = 0; i < 2 && (slash = strrchr(real, '/')); ++i) *slash = '\0'; /* bin/python3 -> prefix */
    for (i = 0; i < (int)(sizeof libdirs / sizeof *libdirs); ++i) {
        snprintf(dir, sizeof dir, "%s/%s", real, libdirs[i]);
        if ((handle = open_in_folder(dir, minor, t, home, home_size))) return handle;
    }
    if (minor) snprintf(dir, sizeof dir, "%d", minor);
    else strcpy(dir, "X");
    tried_add(t, "%s: no libpython3.%s.so under %s/lib (a Python built without --enable-shared?)", exe, dir,
              real);
    return NULL;
}

/* pyenv's versions, newest first. */
static void *open_pyenv(Tried *t, char *home, size_t home_size) {
    char root[PATH_MAX], dir[PATH_MAX + 300], best[256];
    const char *env = getenv("PYENV_ROOT"), *user = getenv("HOME");
    int tried_minor[NEWEST_MINOR + 1] = {0};
    void *handle;
    if (env && *env) snprintf(root, sizeof root, "%s/versions", env);
    else if (user && *user) snprintf(root, sizeof root, "%s/.pyenv/versions", user);
    else return NULL;
    for (;;) { /* the newest version not tried yet */
        DIR *d = opendir(root);
        struct dirent *e;
        int best_minor = 0, best_patch = -1, major, minor, patch;
        if (!d) return NULL;
        best[0] = '\0';
        while ((e = readdir(d))) {
            const char *dot;
            if (!parse_version(e->d_name, &major, &minor) || major != 3 || minor < OLDEST_MINOR ||
                minor > NEWEST_MINOR || tried_minor[minor] || strlen(e->d_name) >= sizeof best)
                continue;
            dot = strchr(strchr(e->d_name, '.') + 1, '.');
            patch = dot ? atoi(dot + 1) : 0;
            if (minor > best_minor || (minor == best_minor && patch > best_patch)) {
                best_minor = minor;
                best_patch = patch;
                strcpy(best, e->d_name);
            }
        }
        closedir(d);
        if (!best_minor) return NULL;
        tried_minor[best_minor] = 1;
        snprintf(dir, sizeof dir, "%s/%s/lib", root, best);
        if ((handle = open_in_folder(dir, best_minor, t, home, home_size))) return handle;
    }
}

/* Load a libpython for a process that has none (order above), into *handle
 * and home[]; on failure the one-line reason in why[]. */
static int load_libpython(const char *resources, const char *record, void **handle, char *home,
                          size_t home_size, char *why, size_t why_size) {
    static const char *const prefixes[] = {"/usr/local/lib", "/usr/lib/x86_64-linux-gnu", "/usr/lib64",
                                           "/usr/lib", "/opt/conda/lib"};
    const char *setting = getenv(PYTHON_SETTING);
    char *bundled = record_value(record, "python");
    char path[PATH_MAX];
    Tried t;
    int minor, i;
    t.text[0] = '\0';
    *handle = NULL;
    if (setting && *setting) {
        const char *base = strrchr(setting, '/');
        base = base ? base + 1 : setting;
        *handle = strncmp(base, "libpython", 9) == 0 ? open_libpython(setting, &t, 0, home, home_size)
                                                      : open_from_executable(setting, &t, home, home_size);
        free(bundled);
        if (!*handle)
            snprintf(why, why_size, "%s=%s is not a usable Python: %s", PYTHON_SETTING, setting, t.text);
        return *handle != NULL;
    }
    if (bundled) {
        snprintf(path, sizeof path, "%s/%s", resources, bundled);
        free(bundled);
        if ((*handle = open_libpython(path, &t, 0, home, home_size))) return 1;
    }
    for (minor = NEWEST_MINOR; minor >= OLDEST_MINOR && !*handle; --minor) {
        snprintf(path, sizeof path, "libpython3.%d.so.1.0", minor);
        *handle = open_libpython(path, &t, 1, home, home_size);
    }
    if (!*handle) tried_add(&t, "libpython3.%d-3.%d.so.1.0 on the loader's path: none usable", OLDEST_MINOR,
                            NEWEST_MINOR);
    for (i = 0; !*handle && i < (int)(sizeof prefixes / sizeof *prefixes); ++i)
        *handle = open_in_folder(prefixes[i], 0, &t, home, home_size);
    if (!*handle) *handle = open_pyenv(&t, home, home_size);
    if (!*handle) {
        tried_add(&t, "%s, ~/.pyenv/versions: none usable", "/usr/local/lib, /usr/lib*, /opt/conda/lib");
        snprintf(why, why_size,
                 "no Python 3.%d or newer found (install CPython 3.%d+ with its shared libpython, or set %s "
                 "to a libpython3.X.so or a python3 executable); tried: %s",
                 OLDEST_MINOR, OLDEST_MINOR, PYTHON_SETTING, t.text);
    }
    return *handle != NULL;
}

static int bind_python(void *handle, char *why, size_t why_size) {
#define BIND(name)                                                                  \
    p_##name = (__typeof__(name) *)dlsym(handle, #name);                            \
    if (!p_##name) {                                                                \
        snprintf(why, why_size, "Python %.20s lacks the function %s", p_Py_GetVersion ? p_Py_GetVersion() : "?", #name); \
        return 0;                                                                   \
    }
    int major = 0, minor = 0;
    p_Py_GetVersion = (__typeof__(Py_GetVersion) *)dlsym(handle, "Py_GetVersion");
    if (!p_Py_GetVersion || !parse_version(p_Py_GetVersion(), &major, &minor) || major != 3 ||
        minor < OLDEST_MINOR) {
        snprintf(why, why_size, "the process runs Python %.20s; this FMU needs CPython 3.%d or newer",
                 p_Py_GetVersion ? p_Py_GetVersion() : "(no Py_GetVersion)", OLDEST_MINOR);
        return 0;
    }
    PY_FUNCTIONS(BIND)
#undef BIND
    return 1;
}

/* ------------------------------------------------------------------ starting Python */
/* PyConfig's layout differs between minor versions: the offsets of the four
 * fields set here, per minor, for x86-64 Linux (default, non-debug builds),
 * measured with offsetof against each version's headers;
 * tests/runtime/test_portable.py checks them against every Python on the machine.
 * Python 3.14 and newer are started through PEP 741's PyInitConfig. */
typedef struct {
    int minor;
    size_t size, home, install_signal_handlers, parse_argv, user_site_directory;
} ConfigLayout;
static const ConfigLayout config_layouts[] = {
    {9, 392, 240, 16, 88, 188},  {10, 392, 256, 16, 80, 192}, {11, 424, 280, 16, 96, 208},
    {12, 432, 288, 16, 104, 216}, {13, 448, 296, 16, 104, 216},
};

typedef struct {
    int _type;
    const char *func, *err_msg;
    int exitcode;
} Status; /* PyStatus, the same from 3.8 to 3.13 */

static int start_python(void *handle, const char *home, int minor, char *why, size_t why_size) {
    const ConfigLayout *layout = NULL;
    size_t i;
    for (i = 0; i < sizeof config_layouts / sizeof *config_layouts; ++i)
        if (config_layouts[i].minor == minor) layout = &config_layouts[i];
    if (layout) {
        union { long double align; unsigned char bytes[1024]; } config;
        void (*init)(void *) = NULL;
        Status (*set_bytes)(void *, wchar_t **, const char *) = NULL;
        Status (*initialize)(const void *) = NULL;
        void (*clear)(void *) = NULL;
        int (*failed)(Status) = NULL;
        Status status;
        *(void **)&init = dlsym(handle, "PyConfig_InitPythonConfig");
        *(void **)&set_bytes = dlsym(handle, "PyConfig_SetBytesString");
        *(void **)&initialize = dlsym(handle, "Py_InitializeFromConfig");
        *(void **)&clear = dlsym(handle, "PyConfig_Clear");
        *(void **)&failed = dlsym(handle, "PyStatus_Exception");
        if (!init || !set_bytes || !initialize || !clear || !failed || layout->size > sizeof config.bytes) {
            snprintf(why, why_size, "Python 3.%d lacks the PyConfig functions", minor);
            return 0;
        }
        init(config.bytes);
        *(int *)(config.bytes + layout->install_signal_handlers) = 0;
        *(int *)(config.bytes + layout->parse_argv) = 0;
        *(int *)(config.bytes + layout->user_site_directory) = 0;
        status = set_bytes(config.bytes, (wchar_t **)(config.bytes + layout->home), home);
        if (!failed(status)) status = initialize(config.bytes);
        clear(config.bytes);
        if (failed(status)) {
            snprintf(why, why_size, "Python 3.%d (home %s) did not start: %s", minor, home,
                     status.err_msg ? status.err_msg : "no reason given");
            return 0;
        }
    } else {
        /* PEP 741 (3.14+): configuration by name */
        void *(*create)(void) = NULL;
        int (*set_str)(void *, const char *, const char *) = NULL;
        int (*set_int)(void *, const char *, int64_t) = NULL;
        int (*initialize)(void *) = NULL;
        int (*get_error)(void *, const char **) = NULL;
        void (*release)(void *) = NULL;
        void *config;
        const char *message = NULL;
        int ok;
        *(void **)&create = dlsym(handle, "PyInitConfig_Create");
        *(void **)&set_str = dlsym(handle, "PyInitConfig_SetStr");
        *(void **)&set_int = dlsym(handle, "PyInitConfig_SetInt");
        *(void **)&initialize = dlsym(handle, "Py_InitializeFromInitConfig");
        *(void **)&get_error = dlsym(handle, "PyInitConfig_GetError");
        *(void **)&release = dlsym(handle, "PyInitConfig_Free");
        if (!create || !set_str || !set_int || !initialize || !get_error || !release) {
            snprintf(why, why_size, "Python 3.%d: no known way to start it (neither PyConfig of 3.9-3.13 nor "
                     "PyInitConfig of 3.14+)", minor);
            return 0;
        }
        config = create();
        if (!config) {
            snprintf(why, why_size, "Python 3.%d: PyInitConfig_Create failed", minor);
            return 0;
        }
        ok = set_str(config, "home", home) == 0 && set_int(config, "install_signal_handlers", 0) == 0 &&
             set_int(config, "parse_argv", 0) == 0 && set_int(config, "user_site_directory", 0) == 0 &&
             initialize(config) == 0;
        if (!ok) {
            get_error(config, &message);
            snprintf(why, why_size, "Python 3.%d (home %s) did not start: %s", minor, home,
                     message ? message : "no reason given");
        }
        release(config);
        if (!ok) return 0;
    }
    p_PyEval_SaveThread();
    return 1;
}

/* Execute bootstrap.py, or reuse the namespace an earlier copy of this
 * library made from the same text: hosts such as fmpy dlclose and dlopen the
 * library for every instance, and a namespace per load would leak.  The
 * namespaces live in sys._fmi2_python_bootstraps ({source text: globals}).
 * GIL held. */
static int run_bootstrap(const char *source, const char *path, char *why, size_t why_size) {
    PyObject *sys = p_PyImport_ImportModule("sys");
    PyObject *cache = NULL, *key = NULL, *ns = NULL, *code = NULL, *module = NULL, *result = NULL;
    int ok = 0;
    if (sys) {
        cache = p_PyObject_GetAttrString(sys, "_fmi2_python_bootstraps");
        if (!cache) {
            p_PyErr_Clear();
            cache = p_PyDict_New();
            if (cache && p_PyObject_SetAttrString(sys, "_fmi2_python_bootstraps", cache) != 0) {
                p_Py_DecRef(cache);
                cache = NULL;
            }
        }
    }
    key = cache ? p_PyUnicode_FromString(source) : NULL;
    ns = key ? p_PyDict_GetItem(cache, key) : NULL; /* borrowed */
    if (ns) {
        p_Py_IncRef(ns);
    } else if (key) {
        code = p_Py_CompileString(source, path, Py_file_input);
        module = code ? p_PyModule_New("fmi2_python_bootstrap") : NULL;
        if (module) {
            PyObject *builtins = p_PyImport_ImportModule("builtins");
            PyObject *started = p_PyBool_FromLong(python_ours);
            PyObject *file = p_PyUnicode_FromString(path);
            ns = p_PyModule_GetDict(module); /* borrowed from module */
            if (builtins && started && file && p_PyDict_SetItemString(ns, "__builtins__", builtins) == 0 &&
                p_PyDict_SetItemString(ns, "STARTED_BY_BINARY", started) == 0 &&
                p_PyDict_SetItemString(ns, "__file__", file) == 0)
                result = p_PyEval_EvalCode(code, ns, ns);
            if (builtins) p_Py_DecRef(builtins);
            if (started) p_Py_DecRef(started);
            if (file) p_Py_DecRef(file);
            if (result && p_PyDict_SetItem(cache, key, ns) == 0) p_Py_IncRef(ns);
            else ns = NULL;
        }
    }
    if (ns) {
        py_none = p_PyDict_GetItemString(ns, "NONE");
        if (py_none) {
            bootstrap_ns = ns; /* kept for the life of the process (one reference) */
            ns = NULL;
            ok = 1;
        }
    }
    if (!ok) {
        PyObject *type = NULL, *value = NULL, *tb = NULL, *text = NULL;
        p_PyErr_Fetch(&type, &value, &tb);
        if (value) text = p_PyObject_Str(value);
        snprintf(why, why_size, "%s failed: %s", path,
                 text && p_PyUnicode_AsUTF8(text) ? p_PyUnicode_AsUTF8(text) : "no exception text");
        p_PyErr_Clear();
        if (text) p_Py_DecRef(text);
        if (type) p_Py_DecRef(type);
        if (value) p_Py_DecRef(value);
        if (tb) p_Py_DecRef(tb);
    }
    if (ns) p_Py_DecRef(ns);
    if (result) p_Py_DecRef(result);
    if (module) p_Py_DecRef(module);
    if (code) p_Py_DecRef(code);
    if (key) p_Py_DecRef(key);
    if (cache) p_Py_DecRef(cache);
    if (sys) p_Py_DecRef(sys);
    return ok;
}

/* Bind to (or start) Python and run bootstrap.py; once per copy of the library. */
int ensure_python(const char *resources, char *why, size_t why_size) {
    char path[PATH_MAX + 64], home[PATH_MAX];
    char *record = NULL, *source = NULL;
    void *handle = RTLD_DEFAULT;
    int ok = 0, major = 0, minor = 0;
    PyGILState_STATE gil;

    pthread_mutex_lock(&state_lock);
    if (python_ready) {
        pthread_mutex_unlock(&state_lock);
        return 1;
    }
    snprintf(path, sizeof path, "%s/%s", resources, RECORD_FILE);
    record = read_file(path, NULL);
    if (!record) {
        snprintf(why, why_size, "cannot read %s (written by the build: python build.py build)", path);
        goto done;
    }
    home[0] = '\0';
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized") &&
        !load_libpython(resources, record, &handle, home, sizeof home, why, why_size))
        goto done;
    if (!bind_python(handle, why, why_size)) goto done;
    parse_version(p_Py_GetVersion(), &major, &minor);
    if (!p_Py_IsInitialized()) {
        if (!home[0]) { /* a libpython the host loaded but did not start */
            Dl_info info;
            if (!dladdr(*(void **)&p_Py_GetVersion, &info) || !info.dli_fname ||
                !home_of(info.dli_fname, minor, home, sizeof home)) {
                snprintf(why, why_size, "Python %.20s is loaded but not started, and its standard library "
                         "is not found beside it", p_Py_GetVersion());
                goto done;
            }
        }
        if (!start_python(handle, home, minor, why, why_size)) goto done;
        python_ours = 1;
    }
    snprintf(path, sizeof path, "%s/%s", resources, BOOTSTRAP_FILE);
    source = read_file(path, NULL);
    if (!source) {
        snprintf(why, why_size, "cannot read %s", path);
        goto done;
    }
    gil = p_PyGILState_Ensure();
    ok = run_bootstrap(source, path, why, why_size);
    p_PyGILState_Release(gil);
    python_ready = ok;
done:
    pthread_mutex_unlock(&state_lock);
    free(record);
    free(source);
    return ok;
}

PyObject *bootstrap_function(const char *name) {
    return p_PyDict_GetItemString(bootstrap_ns, name); /* borrowed */
}
