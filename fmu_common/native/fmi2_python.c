/*
 * fmi2_python.c -- the project's FMI 2.0 binary for its Python FMUs: co-simulation, and
 * Model Exchange for a class that offers it (fmu_common.model_exchange; the bootstrap decides).
 *
 * One shared library, copied into every FMU as binaries/linux64/<modelIdentifier>.so.
 * It runs the FMU's Python class (a pythonfmu Fmi2Slave, the project's FmuBase)
 * in the process's Python interpreter, or in one it starts itself:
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
 * No Python symbol is linked: every Python function is called through a
 * pointer from dlsym, and no macro that touches a Python data symbol
 * (Py_None, Py_INCREF/Py_DECREF, PyExc_*) is used, because hosts such as FMI
 * Library load FMUs with RTLD_NOW | RTLD_LOCAL before any libpython exists.
 *
 * Protocol with Python: resources/fmi2_python_bootstrap.py (written by the
 * build from fmu_common/native/bootstrap.py) is executed
 * once per loaded copy of this library; its instantiate() returns the slave
 * object (pythonfmu's Fmi2Slave contract: setup_experiment, do_step, get_real,
 * set_real, ..., _get_fmu_state, _fmu_state_to_bytes, log_queue) plus the
 * exception class that means fmi2Error (fmu_common.base.FmuError) and the
 * type code of every value reference.
 *
 * Status: an exception of that class -> fmi2Error, its message logged once
 * (category logStatusError); do_step returning False -> fmi2Discard; any other
 * exception -> fmi2Fatal with the traceback logged (logStatusFatal), after
 * which only fmi2FreeInstance is accepted.  Lifetime and threads: see
 * docs/fmi-notes.md.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dirent.h>
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define RECORD_FILE "fmi2_python.txt"
#define BOOTSTRAP_FILE "fmi2_python_bootstrap.py" /* a copy of fmu_common/native/bootstrap.py */
#define MAX_CATEGORIES 16
#define MAX_INPUT_TUPLES 8 /* tuples of input references the stepping fast path remembers */

/* ------------------------------------------------------------------ Python API through pointers */
/* The functions every CPython 3.9 and newer exports with the same signature
 * (checked with nm on 3.9-3.13).  PyObject_Vectorcall is not among them
 * (3.9 and 3.10 only inline it): calls go through PyObject_VectorcallDict. */
#define PY_FUNCTIONS(X)                                                                    \
    X(Py_IsInitialized) X(Py_GetVersion) X(PyGILState_Ensure) X(PyGILState_Release)      \
    X(PyGILState_GetThisThreadState) X(PyEval_SaveThread)                                 \
    X(Py_IncRef) X(Py_DecRef) X(PyErr_Occurred) X(PyErr_Fetch)                            \
    X(PyErr_NormalizeException) X(PyErr_Clear) X(PyErr_GivenExceptionMatches)             \
    X(PyObject_GetAttrString) X(PyObject_VectorcallDict) X(PyObject_Str) X(PyObject_IsTrue) \
    X(PyObject_RichCompareBool) X(PyUnicode_FromString) X(PyUnicode_AsUTF8)               \
    X(PyFloat_FromDouble) X(PyFloat_AsDouble) X(PyLong_FromUnsignedLong) X(PyLong_FromLong) \
    X(PyLong_AsLong) X(PyBool_FromLong) X(PyTuple_New) X(PyTuple_SetItem)                 \
    X(PySequence_Fast) X(PyList_Size) X(PyList_GetItem) X(PyList_SetSlice) X(PyList_New)  \
    X(PyList_Append) X(PyBytes_FromStringAndSize) X(PyBytes_AsStringAndSize) X(PyModule_New) \
    X(PyModule_GetDict) X(PyDict_SetItemString) X(PyDict_GetItemString)                   \
    X(PyImport_ImportModule) X(Py_CompileString) X(PyEval_EvalCode) X(PyObject_SetAttrString)     \
    X(PyDict_New) X(PyDict_GetItem) X(PyDict_SetItem) X(PyErr_SetInterrupt)

#define DECLARE_POINTER(name) static __typeof__(name) *p_##name;
PY_FUNCTIONS(DECLARE_POINTER)

/* Process-wide state of this copy of the library.  python_ready: the
 * pointers above are bound and an interpreter runs.  bootstrap_ns: the
 * globals of bootstrap.py, executed once per loaded copy (released never: the
 * interpreter may be gone when the library is unloaded at exit).  Guarded by
 * state_lock until python_ready. */
static pthread_mutex_t state_lock = PTHREAD_MUTEX_INITIALIZER;
static int python_ready = 0;
static int python_ours = 0;
static PyObject *bootstrap_ns = NULL;
static PyObject *py_none = NULL;

/* ------------------------------------------------------------------ the instance */
typedef enum { TYPE_REAL = 'R', TYPE_INTEGER = 'I', TYPE_BOOLEAN = 'B', TYPE_STRING = 'S' } VarType;

/* One tuple of Real value references an fmi2SetReal named (the stepping fast
 * path, issue 11).  names != NULL: the slave's _fmi2_inputs accepted it, so
 * while stepping a call whose values are all finite and inside [low, high]
 * is buffered here and handed to _fmi2_step with the next doStep; names ==
 * NULL: refused, always set through set_real. */
typedef struct {
    fmi2ValueReference *vrs;
    size_t n;
    double *low, *high, *values;
    PyObject *refs;                  /* vrs as a tuple of int (for set_real when flushed) */
    PyObject *names;                 /* tuple of the variables' names, or NULL: refused */
} InputTuple;

/* The first word of every Instance and State: see "known pointers" below. */
typedef struct Slot {
    unsigned long tag;               /* the pool's tag while live, 0 when free (atomic) */
    struct Slot *next;               /* the pool's queue of free slots, or a list being freed */
} Slot;

typedef struct {
    Slot slot;                       /* first: an Instance is a slot of instance_pool */
    char *instance_name;
    char *guid;                      /* as the host passed it: checked by bootstrap.instantiate */
    char *resources;                 /* file system path of the FMU's resources/ folder */
    fmi2CallbackFunctions callbacks;
    int logging_on;
    int errors_always;               /* forward error messages even with logging off */
    int visible;
    int n_categories;
    char *categories[MAX_CATEGORIES];
    int category_on[MAX_CATEGORIES];
    int fatal;                       /* after fmi2Fatal only fmi2FreeInstance */
    int model_exchange;              /* instantiated as fmi2ModelExchange (else fmi2CoSimulation) */
    fmi2Real last_successful_time;
    fmi2Status last_step_status;
    /* Python objects (owned references, released in release_slave) */
    PyObject *slave, *error_class, *queue, *strings;
    PyObject *m_do_step, *m_get_real, *m_set_real, *m_get_integer, *m_set_integer;
    PyObject *m_get_boolean, *m_set_boolean, *m_get_string, *m_set_string;
    char *types;                     /* type code per value reference */
    size_t n_vars;
    PyObject *last_error;            /* text of the last error-level message forwarded */
    /* The stepping fast path (issue 11; docs/fmi-notes.md).  m_fast_step NULL: none
     * (a slave that is not an FmuBase, or one that changes how values are read). */
    PyObject *m_fast_step, *m_fast_inputs;   /* slave._fmi2_step, slave._fmi2_inputs */
    fmi2ValueReference *held_vrs;    /* the held Real outputs, in _fmi2_step's order */
    size_t n_held;
    unsigned char *held;             /* per value reference: 1 for a held Real output */
    fmi2Real *cache;                 /* per value reference: its value after the last doStep */
    int cache_valid;                 /* the slave is stepping and cache[] holds its outputs */
    InputTuple tuples[MAX_INPUT_TUPLES];
    int n_tuples;
    int pending;                     /* index of the tuple whose values are buffered, or -1 */
    void *face;                      /* fmi3_python.c's data of an FMI 3.0 instance (malloc'd, owns
                                      * no other memory), freed with the instance; NULL in FMI 2.0 */
} Instance;

/* An fmi2FMUstate: the slave's state object, made by fmi2GetFMUstate or
 * fmi2DeSerializeFMUstate of `owner` and freed by fmi2FreeFMUstate or with
 * its owner (fmi2FreeInstance frees all the instance's memory, FMI 2.0
 * section 2.1.5).  Used only by instances of the owner's FMU (its GUID). */
typedef struct {
    Slot slot;                       /* first: a State is a slot of state_pool */
    Instance *owner;                 /* written under state_pool's lock */
    PyObject *value;                 /* the slave's state object (owned; GIL) */
    PyObject *bytes;                 /* its serialized form, cached for Size and Serialize, or NULL */
} State;

/* ------------------------------------------------------------------ known pointers */
/* Issue 23 item 14: a pointer the host passes as an fmi2Component or an
 * fmi2FMUstate is used only if this copy of the library made it and has not
 * freed it; anything else (a foreign pointer, a second fmi2FreeInstance, a
 * call after free) is answered with fmi2Error (logged where the instance is
 * known) or, by fmi2FreeInstance, ignored.
 *
 * Every Instance and State is a slot of a pool: chunks of slots whose memory
 * is returned to the allocator only when the library is unloaded (its
 * destructor); the first chunk is static (no allocation for the first 16
 * instances and states, and the cheapest check).  A pointer is known if it
 * is the start of a slot of one of the pool's chunks (address arithmetic
 * only: a foreign pointer is never read) and that slot's tag is the pool's
 * (set when the slot is handed out, cleared when it is freed).  The check
 * takes no lock (the chunks are only ever appended, published by n_chunks;
 * tags are atomic): 13-14 instructions on the hot path (doStep, getReal,
 * setReal; benchmarks/binary_call_instructions.py).  Slots are handed out
 * and freed under the pool's lock: a slot never used first, then the one
 * freed longest ago, and a new chunk only when none is free; so a stale
 * pointer reaches a new instance only once every slot never used and every
 * slot freed before it were handed out again (pointer identity cannot tell
 * more).
 * Lock order: a pool's lock is never held while taking the GIL or calling
 * Python. */
#define POOL_CHUNKS 24 /* chunk k holds FIRST_SLOTS << k slots: 16 * (2^24 - 1) in all */
#define FIRST_SLOTS 16
#define INSTANCE_TAG 0x464d49326e737431UL /* "FMI2nst1" */
#define STATE_TAG 0x464d493273746131UL    /* "FMI2sta1" */
#define POW2_AT_LEAST(n) ((n) <= 64 ? 64 : (n) <= 128 ? 128 : (n) <= 256 ? 256 : (n) <= 512 ? 512 \
                          : (n) <= 1024 ? 1024 : (n) <= 2048 ? 2048 : 4096)

typedef struct {
    const unsigned long tag;
    const size_t stride;             /* a power of two: a slot's offset in its chunk is a multiple */
    char *chunks[POOL_CHUNKS];       /* written once, before n_chunks counts it */
    int n_chunks;                    /* read without the lock (acquire), written under it (release) */
    size_t used;                     /* slots of the last chunk handed out at least once */
    size_t out;                      /* slots handed out and not given back */
    Slot *free_head, *free_tail;     /* free slots, oldest first */
    pthread_mutex_t lock;
} Pool;

typedef char instance_fits_its_slot[POW2_AT_LEAST(sizeof(Instance)) >= sizeof(Instance) ? 1 : -1];
typedef char state_fits_its_slot[POW2_AT_LEAST(sizeof(State)) >= sizeof(State) ? 1 : -1];
#define INSTANCE_STRIDE POW2_AT_LEAST(sizeof(Instance))
#define STATE_STRIDE POW2_AT_LEAST(sizeof(State))
static union { Instance in; char slot[INSTANCE_STRIDE]; } first_instances[FIRST_SLOTS];
static union { State state; char slot[STATE_STRIDE]; } first_states[FIRST_SLOTS];
static Pool instance_pool = {INSTANCE_TAG, INSTANCE_STRIDE, {(char *)first_instances}, 1, 0, 0, NULL, NULL,
                             PTHREAD_MUTEX_INITIALIZER};
static Pool state_pool = {STATE_TAG, STATE_STRIDE, {(char *)first_states}, 1, 0, 0, NULL, NULL,
                          PTHREAD_MUTEX_INITIALIZER};

/* The live slot at `offset` bytes into a chunk of slots of `stride` bytes, or NULL. */
static inline Slot *live_slot(const void *p, uintptr_t offset, size_t stride, unsigned long tag) {
    if (offset & (stride - 1)) return NULL;
    return __atomic_load_n(&((const Slot *)p)->tag, __ATOMIC_ACQUIRE) == tag ? (Slot *)p : NULL;
}

/* pool_find beyond the first chunk. */
static Slot *pool_find_allocated(Pool *pool, const void *p, size_t stride, unsigned long tag) {
    int k, n = __atomic_load_n(&pool->n_chunks, __ATOMIC_ACQUIRE);
    for (k = 1; k < n; ++k) {
        uintptr_t offset = (uintptr_t)p - (uintptr_t)pool->chunks[k]; /* wraps (huge) below the chunk */
        if (offset < (FIRST_SLOTS * stride) << k) return live_slot(p, offset, stride, tag);
    }
    return NULL;
}

/* The live slot `p` points to, or NULL: never reads memory outside the pool.
 * first, stride and tag are the pool's, as constants (the hot path: a few
 * instructions for a slot of the first chunk). */
static inline Slot *pool_find(Pool *pool, const void *p, const void *first, size_t stride, unsigned long tag) {
    uintptr_t offset = (uintptr_t)p - (uintptr_t)first;
    if (offset < FIRST_SLOTS * stride) return live_slot(p, offset, stride, tag);
    return pool_find_allocated(pool, p, stride, tag);
}
#define find_instance(p) \
    ((Instance *)pool_find(&instance_pool, (p), first_instances, INSTANCE_STRIDE, INSTANCE_TAG))
#define find_state(p) ((State *)pool_find(&state_pool, (p), first_states, STATE_STRIDE, STATE_TAG))

/* A zeroed slot that is not live yet (pool_publish makes it so), or NULL:
 * out of memory. */
static Slot *pool_take(Pool *pool) {
    Slot *slot = NULL;
    pthread_mutex_lock(&pool->lock);
    if (pool->used < (size_t)FIRST_SLOTS << (pool->n_chunks - 1)) { /* never used before */
        slot = (Slot *)(pool->chunks[pool->n_chunks - 1] + pool->used++ * pool->stride);
    } else if (pool->free_head) {
        slot = pool->free_head;
        pool->free_head = slot->next;
        if (!pool->free_head) pool->free_tail = NULL;
    } else if (pool->n_chunks < POOL_CHUNKS) {
        char *chunk = calloc((size_t)FIRST_SLOTS << pool->n_chunks, pool->stride);
        if (chunk) {
            pool->chunks[pool->n_chunks] = chunk;
            __atomic_store_n(&pool->n_chunks, pool->n_chunks + 1, __ATOMIC_RELEASE);
            pool->used = 1;
            slot = (Slot *)chunk;
        }
    }
    if (slot) pool->out++;
    pthread_mutex_unlock(&pool->lock);
    if (slot) /* all but the tag, which is 0 (a stale pointer may be reading it) */
        memset((char *)slot + sizeof slot->tag, 0, pool->stride - sizeof slot->tag);
    return slot;
}

static void pool_publish(Pool *pool, Slot *slot) {
    __atomic_store_n(&slot->tag, pool->tag, __ATOMIC_RELEASE);
}

/* Make a live slot unknown; 0 if it was not live (freed already). */
static int pool_retire(Pool *pool, Slot *slot) {
    int live;
    pthread_mutex_lock(&pool->lock);
    live = __atomic_load_n(&slot->tag, __ATOMIC_ACQUIRE) == pool->tag;
    if (live) __atomic_store_n(&slot->tag, 0UL, __ATOMIC_RELEASE);
    pthread_mutex_unlock(&pool->lock);
    return live;
}

/* Give back a slot that is not live (retired, or never published), once its
 * contents are released. */
static void pool_give_back(Pool *pool, Slot *slot) {
    pthread_mutex_lock(&pool->lock);
    slot->next = NULL;
    if (pool->free_tail) pool->free_tail->next = slot;
    else pool->free_head = slot;
    pool->free_tail = slot;
    pool->out--;
    pthread_mutex_unlock(&pool->lock);
}

/* Retire every live state of `owner`; the list of them (linked by next). */
static State *retire_states_of(const Instance *owner) {
    Slot *list = NULL;
    int k;
    size_t i, n;
    pthread_mutex_lock(&state_pool.lock);
    for (k = 0; k < state_pool.n_chunks; ++k) {
        n = k == state_pool.n_chunks - 1 ? state_pool.used : (size_t)FIRST_SLOTS << k;
        for (i = 0; i < n; ++i) {
            State *state = (State *)(state_pool.chunks[k] + i * state_pool.stride);
            if (__atomic_load_n(&state->slot.tag, __ATOMIC_ACQUIRE) == STATE_TAG && state->owner == owner) {
                __atomic_store_n(&state->slot.tag, 0UL, __ATOMIC_RELEASE);
                state->slot.next = list;
                list = &state->slot;
            }
        }
    }
    pthread_mutex_unlock(&state_pool.lock);
    return (State *)list;
}

/* At unload (nothing of this copy can be called any more): the allocated
 * chunks, unless a slot is still out (a host that exits without freeing
 * everything may still be inside a call on another thread; what those slots
 * hold is not released either). */
__attribute__((destructor)) static void free_pools(void) {
    Pool *pools[] = {&instance_pool, &state_pool};
    size_t p;
    int k;
    for (p = 0; p < sizeof pools / sizeof pools[0]; ++p) {
        int n = pools[p]->n_chunks;
        if (pools[p]->out) continue;
        __atomic_store_n(&pools[p]->n_chunks, 1, __ATOMIC_RELEASE);
        for (k = 1; k < n; ++k) {
            free(pools[p]->chunks[k]);
            pools[p]->chunks[k] = NULL;
        }
    }
}

/* ------------------------------------------------------------------ logging */
static void log_message(Instance *in, fmi2Status status, const char *category, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static int category_enabled(const Instance *in, const char *category) {
    int i;
    for (i = 0; i < in->n_categories; ++i)
        if (strcmp(in->categories[i], category) == 0) return in->category_on[i];
    return 1; /* a category not declared (none of ours): follows loggingOn */
}

/* Every message goes through here: a category is always passed (never NULL),
 * errors are forwarded whatever loggingOn says (FMI 2.0: loggingOn switches
 * debug logging), and '%' is escaped because hosts pass the message to
 * printf-like functions as a format. */
static void log_text(Instance *in, fmi2Status status, const char *category, const char *text) {
    size_t n = 0, i, j;
    char *escaped;
    if (!in || !in->callbacks.logger) return;
    if (!category || !*category) category = "logAll";
    if (!(in->logging_on && category_enabled(in, category)) && !(status >= fmi2Error && in->errors_always))
        return;
    for (i = 0; text[i]; ++i) n += text[i] == '%' ? 2 : 1;
    escaped = malloc(n + 1);
    if (!escaped) return;
    for (i = 0, j = 0; text[i]; ++i) {
        escaped[j++] = text[i];
        if (text[i] == '%') escaped[j++] = '%';
    }
    escaped[j] = '\0';
    in->callbacks.logger(in->callbacks.componentEnvironment, in->instance_name, status, category, escaped);
    free(escaped);
}

static void log_message(Instance *in, fmi2Status status, const char *category, const char *fmt, ...) {
    char buffer[8192];
    va_list args;
    va_start(args, fmt);
    vsnprintf(buffer, sizeof buffer, fmt, args);
    va_end(args);
    log_text(in, status, category, buffer);
}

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
 * tests/test_portable.py checks them against every Python on the machine.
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
static int ensure_python(const char *resources, char *why, size_t why_size) {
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

/* Take the GIL.  A host thread that has no Python thread state gets one that
 * it keeps for the life of the process (PyGILState_Ensure would otherwise
 * create and destroy one per call: about 11 us). */
static PyGILState_STATE enter_python(void) {
    if (!p_PyGILState_GetThisThreadState()) {
        p_PyGILState_Ensure();
        p_PyEval_SaveThread();
    }
    return p_PyGILState_Ensure();
}

#define leave_python(gil) p_PyGILState_Release(gil)

/* ------------------------------------------------------------------ calling the slave */
static PyObject *bootstrap_function(const char *name) {
    return p_PyDict_GetItemString(bootstrap_ns, name); /* borrowed */
}

static PyObject *call(PyObject *callable, PyObject *const *args, size_t nargs) {
    return p_PyObject_VectorcallDict(callable, args, nargs, NULL);
}

/* Forward the messages the slave queued (pythonfmu's LogMsg: status, category, msg). */
static void drain_log(Instance *in) {
    Py_ssize_t i, n;
    if (!in->queue) return;
    n = p_PyList_Size(in->queue);
    if (n <= 0) return;
    for (i = 0; i < n; ++i) {
        PyObject *item = p_PyList_GetItem(in->queue, i); /* borrowed */
        PyObject *status = item ? p_PyObject_GetAttrString(item, "status") : NULL;
        PyObject *category = item ? p_PyObject_GetAttrString(item, "category") : NULL;
        PyObject *msg = item ? p_PyObject_GetAttrString(item, "msg") : NULL;
        PyObject *text = msg ? p_PyObject_Str(msg) : NULL;
        long level = status ? p_PyLong_AsLong(status) : 0;
        const char *cat = category && category != py_none ? p_PyUnicode_AsUTF8(category) : NULL;
        const char *utf8 = text ? p_PyUnicode_AsUTF8(text) : NULL;
        if (level < fmi2OK || level > fmi2Fatal) level = fmi2OK;
        if (utf8) {
            log_text(in, (fmi2Status)level, cat, utf8);
            if (level >= fmi2Error) {
                if (in->last_error) p_Py_DecRef(in->last_error);
                in->last_error = text;
                text = NULL;
            }
        }
        p_PyErr_Clear();
        if (status) p_Py_DecRef(status);
        if (category) p_Py_DecRef(category);
        if (msg) p_Py_DecRef(msg);
        if (text) p_Py_DecRef(text);
    }
    if (p_PyList_SetSlice(in->queue, 0, n, NULL) != 0) p_PyErr_Clear();
}

/* The Python call failed: map its exception to a status and log it once. */
static fmi2Status python_failed(Instance *in, const char *function) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    fmi2Status status;
    int interrupted = 0;
    in->cache_valid = 0; /* the slave refused or failed: its state is its own again */
    in->pending = -1;
    p_PyErr_Fetch(&type, &value, &tb);
    p_PyErr_NormalizeException(&type, &value, &tb);
    drain_log(in);
    if (type && in->error_class && p_PyErr_GivenExceptionMatches(type, in->error_class)) {
        PyObject *text = value ? p_PyObject_Str(value) : NULL;
        const char *utf8 = text ? p_PyUnicode_AsUTF8(text) : NULL;
        /* FmuBase.fail may have logged the same line already: say it once */
        int said = text && in->last_error && p_PyObject_RichCompareBool(text, in->last_error, Py_EQ) == 1;
        p_PyErr_Clear();
        if (!said) log_text(in, fmi2Error, "logStatusError", utf8 ? utf8 : "error without a message");
        if (text) p_Py_DecRef(text);
        status = fmi2Error;
    } else {
        PyObject *format = bootstrap_function("format_exception");
        PyObject *interrupt = bootstrap_function("KEYBOARD_INTERRUPT");
        PyObject *args[3] = {type ? type : py_none, value ? value : py_none, tb ? tb : py_none};
        PyObject *text = format ? call(format, args, 3) : NULL;
        const char *utf8 = text ? p_PyUnicode_AsUTF8(text) : NULL;
        const char *prefix = ": unexpected Python exception in ";
        char *line;
        p_PyErr_Clear();
        if (!utf8) utf8 = "(traceback unavailable)";
        /* the whole traceback: its last line, the exception, matters most */
        line = malloc(strlen(function) + strlen(prefix) + strlen(in->instance_name) + strlen(utf8) + 3);
        if (line) {
            sprintf(line, "%s%s%s: %s", function, prefix, in->instance_name, utf8);
            log_text(in, fmi2Fatal, "logStatusFatal", line);
            free(line);
        }
        if (text) p_Py_DecRef(text);
        interrupted = type && interrupt && p_PyErr_GivenExceptionMatches(type, interrupt);
        in->fatal = 1;
        status = fmi2Fatal;
    }
    if (in->last_error) {
        p_Py_DecRef(in->last_error);
        in->last_error = NULL;
    }
    if (type) p_Py_DecRef(type);
    if (value) p_Py_DecRef(value);
    if (tb) p_Py_DecRef(tb);
    /* Ctrl-C in a Python host interrupted the FMU's Python code: hand the
     * interrupt back to the host's main thread (it would be lost).  Last,
     * after every release above: a finalizer that a release runs would
     * otherwise take the pending interrupt and lose it ("Exception ignored"). */
    if (interrupted) p_PyErr_SetInterrupt();
    return status;
}

/* After a Python call: forward the queued messages and map the result.
 * Consumes `result`. */
static fmi2Status finish(Instance *in, PyObject *result, const char *function) {
    if (!result) return python_failed(in, function);
    p_Py_DecRef(result);
    drain_log(in);
    if (in->last_error) {
        p_Py_DecRef(in->last_error);
        in->last_error = NULL;
    }
    return fmi2OK;
}


/* ------------------------------------------------------------------ the stepping fast path */
/* Issue 11, docs/fmi-notes.md.  While the slave is stepping (cache_valid: from
 * a doStep that returned its held outputs until the next Python call that may
 * change them or its state), an fmi2GetReal of held outputs only is answered
 * from cache[], and an fmi2SetReal of an accepted tuple of inputs whose values
 * are all finite and inside the variables' [min, max] is buffered; the buffer
 * goes to Python with the next doStep (_fmi2_step), or through set_real before
 * any other Python call (flush_inputs), so the slave sees every value in the
 * host's order.  Anything else (a value it would refuse, another variable,
 * another state) is a Python call exactly as without the fast path, so the
 * state machine and every message stay in Python. */

/* One learnt input tuple's arrays, freed and cleared. */
static void free_input_tuple(InputTuple *t) {
    free(t->vrs);
    free(t->low);
    free(t->high);
    free(t->values);
    t->vrs = NULL;
    t->low = t->high = t->values = NULL;
}

/* The C memory of the fast path (no Python object: safe after a host
 * finalized its interpreter). */
static void free_fast_path_memory(Instance *in) {
    int i;
    for (i = 0; i < in->n_tuples; ++i)
        free_input_tuple(&in->tuples[i]);
    free(in->held);
    free(in->cache);
    free(in->held_vrs);
    in->held = NULL;
    in->cache = NULL;
    in->held_vrs = NULL;
    in->n_held = 0;
    in->cache_valid = 0;
}

/* Forget the fast path's Python objects and memory: GIL held. */
static void release_fast_path(Instance *in) {
    int i;
    for (i = 0; i < in->n_tuples; ++i) {
        if (in->tuples[i].refs) p_Py_DecRef(in->tuples[i].refs);
        if (in->tuples[i].names) p_Py_DecRef(in->tuples[i].names);
        in->tuples[i].refs = in->tuples[i].names = NULL;
    }
    free_fast_path_memory(in);
    in->n_tuples = 0;
    in->pending = -1;
    if (in->m_fast_step) p_Py_DecRef(in->m_fast_step);
    if (in->m_fast_inputs) p_Py_DecRef(in->m_fast_inputs);
    in->m_fast_step = in->m_fast_inputs = NULL;
}

/* After the slave was created: its held outputs (slave._fmi2_held_outputs():
 * the value references of the Real ones, then of the Boolean ones).  A slave
 * without the method (not an FmuBase) or with no held output gets no fast
 * path.  GIL held; 0 on an error (logged or a Python exception set). */
static int setup_fast_path(Instance *in) {
    PyObject *method = p_PyObject_GetAttrString(in->slave, "_fmi2_held_outputs");
    PyObject *answer, *pair = NULL, *groups[2] = {NULL, NULL};
    Py_ssize_t i, n = 0;
    int ok = 0, g;
    in->pending = -1;
    if (!method) { /* not an FmuBase: the FMI methods only */
        p_PyErr_Clear();
        return 1;
    }
    answer = call(method, NULL, 0);
    p_Py_DecRef(method);
    pair = answer ? p_PySequence_Fast(answer, "_fmi2_held_outputs() must return (Real, Boolean) references") : NULL;
    if (answer) p_Py_DecRef(answer);
    if (!pair) return 0;
    if (PySequence_Fast_GET_SIZE(pair) != 2) {
        log_text(in, fmi2Error, "logStatusError", "fmi2Instantiate: _fmi2_held_outputs() must return two sequences");
        goto done;
    }
    for (g = 0; g < 2; ++g) {
        groups[g] = p_PySequence_Fast(PySequence_Fast_ITEMS(pair)[g], "held outputs must be a sequence");
        if (!groups[g]) goto done;
        n += PySequence_Fast_GET_SIZE(groups[g]);
    }
    if (n == 0) {
        ok = 1;
        goto done;
    }
    in->held = calloc(in->n_vars, 1);
    in->cache = calloc(in->n_vars, sizeof *in->cache);
    in->held_vrs = malloc((size_t)n * sizeof *in->held_vrs);
    if (!in->held || !in->cache || !in->held_vrs) {
        log_text(in, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        goto done;
    }
    for (g = 0; g < 2; ++g) {
        for (i = 0; i < PySequence_Fast_GET_SIZE(groups[g]); ++i) {
            long vr = p_PyLong_AsLong(PySequence_Fast_ITEMS(groups[g])[i]);
            if (p_PyErr_Occurred()) goto done;
            if (vr < 0 || (size_t)vr >= in->n_vars || in->types[vr] != (g == 0 ? TYPE_REAL : TYPE_BOOLEAN)) {
                log_message(in, fmi2Error, "logStatusError",
                            "fmi2Instantiate: _fmi2_held_outputs() names value reference %ld, not a %s variable",
                            vr, g == 0 ? "Real" : "Boolean");
                goto done;
            }
            in->held_vrs[in->n_held++] = (fmi2ValueReference)vr;
            in->held[vr] = 1;
        }
    }
    in->m_fast_step = p_PyObject_GetAttrString(in->slave, "_fmi2_step");
    in->m_fast_inputs = in->m_fast_step ? p_PyObject_GetAttrString(in->slave, "_fmi2_inputs") : NULL;
    ok = in->m_fast_step && in->m_fast_inputs;
done:
    for (g = 0; g < 2; ++g)
        if (groups[g]) p_Py_DecRef(groups[g]);
    p_Py_DecRef(pair);
    if (!ok) release_fast_path(in);
    return ok;
}

static int find_tuple(const Instance *in, const fmi2ValueReference vr[], size_t nvr) {
    int i;
    for (i = 0; i < in->n_tuples; ++i)
        if (in->tuples[i].n == nvr && memcmp(in->tuples[i].vrs, vr, nvr * sizeof *vr) == 0) return i;
    return -1;
}

/* After set_real accepted the tuple `refs` (= vr) while stepping: ask the
 * slave once whether later calls may be buffered (_fmi2_inputs: names and
 * bounds, or None).  When MAX_INPUT_TUPLES are known, the one remembered
 * longest ago is replaced (never the pending one: none is pending here).
 * GIL held; 0 on a Python error. */
static int remember_tuple(Instance *in, const fmi2ValueReference vr[], size_t nvr, PyObject *refs) {
    InputTuple *t;
    PyObject *answer, *fast = NULL, *lows = NULL, *highs = NULL;
    size_t i;
    int ok = 1;
    if (!in->m_fast_inputs || find_tuple(in, vr, nvr) >= 0) return 1;
    if (in->n_tuples == MAX_INPUT_TUPLES) { /* forget the oldest */
        t = &in->tuples[0];
        free(t->vrs);
        free(t->low);
        free(t->high);
        free(t->values);
        if (t->refs) p_Py_DecRef(t->refs);
        if (t->names) p_Py_DecRef(t->names);
        memmove(&in->tuples[0], &in->tuples[1], (MAX_INPUT_TUPLES - 1) * sizeof in->tuples[0]);
        in->n_tuples--;
        memset(&in->tuples[in->n_tuples], 0, sizeof in->tuples[0]);
    }
    t = &in->tuples[in->n_tuples];
    t->vrs = malloc(nvr * sizeof *vr);
    t->low = malloc(nvr * sizeof *t->low);
    t->high = malloc(nvr * sizeof *t->high);
    t->values = malloc(nvr * sizeof *t->values);
    if (!t->vrs || !t->low || !t->high || !t->values) {
        free_input_tuple(t);
        return 1; /* no memory for the fast path: set_real goes on serving the tuple */
    }
    memcpy(t->vrs, vr, nvr * sizeof *vr);
    t->n = nvr;
    t->refs = refs;
    p_Py_IncRef(refs);
    in->n_tuples++;
    answer = call(in->m_fast_inputs, &refs, 1);
    if (!answer) return 0;
    if (answer != py_none) {
        fast = p_PySequence_Fast(answer, "_fmi2_inputs() must return None or (names, minima, maxima)");
        if (fast && PySequence_Fast_GET_SIZE(fast) == 3) {
            lows = p_PySequence_Fast(PySequence_Fast_ITEMS(fast)[1], "minima must be a sequence");
            highs = lows ? p_PySequence_Fast(PySequence_Fast_ITEMS(fast)[2], "maxima must be a sequence") : NULL;
        }
        if (highs && (size_t)PySequence_Fast_GET_SIZE(lows) == nvr && (size_t)PySequence_Fast_GET_SIZE(highs) == nvr) {
            for (i = 0; i < nvr; ++i) {
                t->low[i] = p_PyFloat_AsDouble(PySequence_Fast_ITEMS(lows)[i]);
                t->high[i] = p_PyFloat_AsDouble(PySequence_Fast_ITEMS(highs)[i]);
            }
            if (!p_PyErr_Occurred()) {
                t->names = PySequence_Fast_ITEMS(fast)[0];
                p_Py_IncRef(t->names);
            }
        }
        ok = !p_PyErr_Occurred();
        if (ok && !t->names) /* a defect of the slave's: the tuple stays on the set_real path */
            log_text(in, fmi2Warning, "logStatusWarning",
                     "fmi2SetReal: _fmi2_inputs() returned no (names, minima, maxima); the values are set "
                     "through set_real");
    }
    if (lows) p_Py_DecRef(lows);
    if (highs) p_Py_DecRef(highs);
    if (fast) p_Py_DecRef(fast);
    p_Py_DecRef(answer);
    return ok;
}

/* Before any Python call but the doStep that takes them: hand the buffered
 * inputs to set_real.  GIL held; 0 on a Python error. */
static int flush_inputs(Instance *in) {
    InputTuple *t;
    PyObject *args[2], *result = NULL;
    size_t i;
    if (in->pending < 0) return 1;
    t = &in->tuples[in->pending];
    in->pending = -1;
    args[0] = t->refs;
    args[1] = p_PyTuple_New((Py_ssize_t)t->n);
    for (i = 0; args[1] && i < t->n; ++i) {
        PyObject *v = p_PyFloat_FromDouble(t->values[i]);
        if (!v || p_PyTuple_SetItem(args[1], (Py_ssize_t)i, v) != 0) {
            p_Py_DecRef(args[1]);
            args[1] = NULL;
        }
    }
    if (args[1]) {
        result = call(in->m_set_real, args, 2);
        p_Py_DecRef(args[1]);
    }
    if (!result) return 0;
    p_Py_DecRef(result);
    return 1;
}

static void release_slave(Instance *in) {
    PyObject **refs[] = {&in->slave, &in->error_class, &in->queue, &in->strings, &in->m_do_step,
                         &in->m_get_real, &in->m_set_real, &in->m_get_integer, &in->m_set_integer,
                         &in->m_get_boolean, &in->m_set_boolean, &in->m_get_string, &in->m_set_string,
                         &in->last_error};
    size_t i;
    for (i = 0; i < sizeof refs / sizeof refs[0]; ++i) {
        if (*refs[i]) p_Py_DecRef(*refs[i]);
        *refs[i] = NULL;
    }
    release_fast_path(in);
    free(in->types);
    in->types = NULL;
    in->n_vars = 0;
}

/* Create the Python slave (fmi2Instantiate, fmi2Reset): GIL held. */
static int create_slave(Instance *in) {
    PyObject *instantiate = bootstrap_function("instantiate");
    PyObject *args[6], *result;
    PyObject *types = NULL;
    int ok = 0, i;
    /* until the slave names its own: the bootstrap's refusals are fmi2Error too */
    in->error_class = p_PyDict_GetItemString(bootstrap_ns, "RuntimeMismatch");
    if (in->error_class) p_Py_IncRef(in->error_class);
    args[0] = p_PyUnicode_FromString(in->resources);
    args[1] = p_PyUnicode_FromString(in->instance_name);
    args[2] = p_PyUnicode_FromString(in->guid);
    args[3] = p_PyBool_FromLong(in->visible);
    args[4] = p_PyBool_FromLong(in->logging_on);
    args[5] = p_PyBool_FromLong(in->model_exchange); /* the bootstrap refuses it for a co-simulation-only class */
    result = instantiate && args[0] && args[1] && args[2] && args[3] && args[4] && args[5]
                 ? call(instantiate, args, 6) : NULL;
    for (i = 0; i < 6; ++i)
        if (args[i]) p_Py_DecRef(args[i]);
    if (!result) goto failed;
    if (result) {
        /* (slave, error class, type codes: str, categories: tuple of str) */
        PyObject *fast = p_PySequence_Fast(result, "instantiate() must return a tuple");
        if (fast && PySequence_Fast_GET_SIZE(fast) == 4) {
            PyObject **items = PySequence_Fast_ITEMS(fast);
            const char *codes = p_PyUnicode_AsUTF8(items[2]);
            PyObject *cats = p_PySequence_Fast(items[3], "categories must be a sequence");
            in->slave = items[0];
            p_Py_IncRef(in->slave);
            p_Py_DecRef(in->error_class);
            in->error_class = items[1];
            p_Py_IncRef(in->error_class);
            if (codes && (in->types = strdup(codes)) != NULL) in->n_vars = strlen(codes);
            if (cats && in->n_categories == 0) { /* after fmi2Reset: kept, with their switches */
                Py_ssize_t i, n = PySequence_Fast_GET_SIZE(cats);
                for (i = 0; i < n && in->n_categories < MAX_CATEGORIES; ++i) {
                    const char *name = p_PyUnicode_AsUTF8(PySequence_Fast_ITEMS(cats)[i]);
                    if (name && !in->categories[in->n_categories]) {
                        in->categories[in->n_categories] = strdup(name);
                        in->category_on[in->n_categories] = 1;
                        in->n_categories++;
                    }
                }
            }
            if (cats) p_Py_DecRef(cats);
            types = items[2];
        }
        if (fast) p_Py_DecRef(fast);
        p_Py_DecRef(result);
    }
    if (in->slave && types && in->types) {
        in->queue = p_PyObject_GetAttrString(in->slave, "log_queue");
        in->m_do_step = p_PyObject_GetAttrString(in->slave, "do_step");
        in->m_get_real = p_PyObject_GetAttrString(in->slave, "get_real");
        in->m_set_real = p_PyObject_GetAttrString(in->slave, "set_real");
        in->m_get_integer = p_PyObject_GetAttrString(in->slave, "get_integer");
        in->m_set_integer = p_PyObject_GetAttrString(in->slave, "set_integer");
        in->m_get_boolean = p_PyObject_GetAttrString(in->slave, "get_boolean");
        in->m_set_boolean = p_PyObject_GetAttrString(in->slave, "set_boolean");
        in->m_get_string = p_PyObject_GetAttrString(in->slave, "get_string");
        in->m_set_string = p_PyObject_GetAttrString(in->slave, "set_string");
        in->strings = p_PyList_New(0);
        ok = in->queue && in->m_do_step && in->m_get_real && in->m_set_real && in->m_get_integer &&
             in->m_set_integer && in->m_get_boolean && in->m_set_boolean && in->m_get_string &&
             in->m_set_string && in->strings;
        if (ok) ok = setup_fast_path(in);
    }
failed:
    if (!ok) {
        if (p_PyErr_Occurred()) python_failed(in, "fmi2Instantiate");
        else log_text(in, fmi2Error, "logStatusError", "fmi2Instantiate: the FMU's Python class did not load");
        release_slave(in);
    }
    return ok;
}

/* The C memory of an instance that is not live (never published, or
 * retired); its slot goes back to the pool. */
static void free_instance_memory(Instance *in) {
    int i;
    if (!in) return;
    free_fast_path_memory(in);
    free(in->types);
    for (i = 0; i < MAX_CATEGORIES; ++i) free(in->categories[i]);
    free(in->instance_name);
    free(in->guid);
    free(in->resources);
    free(in->face);
    pool_give_back(&instance_pool, &in->slot);
}

/* Free the states of an instance being freed (retired: no host call reaches
 * them).  with_python: their Python objects are released (GIL held); without,
 * they went with a finalized interpreter. */
static void free_states_of(const Instance *in, int with_python) {
    State *state = retire_states_of(in);
    while (state) {
        State *next = (State *)state->slot.next;
        if (with_python) {
            if (state->value) p_Py_DecRef(state->value);
            if (state->bytes) p_Py_DecRef(state->bytes);
        }
        pool_give_back(&state_pool, &state->slot);
        state = next;
    }
}

/* FMI 2.0 logging is debug logging: with loggingOn false we still report
 * errors (as the Reference-FMUs do), except to fmpy's logger proxy: it keeps
 * one process-wide Python callback, which dangles once a simulate_fmu(...,
 * logger=...) has returned, so calling it from an instance with the default
 * callbacks crashed the process (measured, docs/fmi-notes.md). */
static int logger_is_fmpy_proxy(fmi2CallbackLogger logger) {
    Dl_info info;
    union { fmi2CallbackLogger f; void *p; } u;
    u.f = logger;
    return logger && dladdr(u.p, &info) && info.dli_fname && strstr(info.dli_fname, "fmpy/logging");
}

/* file:///path, file:/path or file://localhost/path, %-escapes decoded. */
static char *uri_to_path(const char *uri) {
    const char *p = uri;
    char *path, *out;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file:/", 6) == 0) p += 5;
    else if (strncmp(p, "file:", 5) == 0 || strstr(p, "://")) return NULL;
    path = malloc(strlen(p) + 1);
    if (!path) return NULL;
    for (out = path; *p; ++p) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            char *end;
            long c = strtol(hex, &end, 16);
            if (*end == '\0') {
                *out++ = (char)c;
                p += 2;
                continue;
            }
        }
        *out++ = *p;
    }
    *out = '\0';
    while (out > path + 1 && out[-1] == '/') *--out = '\0';
    return path;
}

/* resources/ next to this library (binaries/linux64/x.so -> ../../resources),
 * for hosts that pass no resource location. */
static char *resources_beside_library(void) {
    Dl_info info;
    char *path, *slash;
    int up;
    if (!dladdr((void *)&fmi2Instantiate, &info) || !info.dli_fname) return NULL;
    path = malloc(strlen(info.dli_fname) + sizeof "/resources");
    if (!path) return NULL;
    strcpy(path, info.dli_fname);
    for (up = 0; up < 3; ++up) {
        slash = strrchr(path, '/');
        if (!slash) {
            free(path);
            return NULL;
        }
        *slash = '\0';
    }
    strcat(path, "/resources");
    return path;
}

/* ------------------------------------------------------------------ entry points */
/* Every entry point but fmi2FreeInstance: an unknown or freed instance
 * (known pointers, above) has no logger to say so. */
#define CHECK_INSTANCE(c, function)                                                       \
    Instance *in = find_instance(c);                                                      \
    if (!in) return fmi2Error;                                                            \
    if (in->fatal) {                                                                      \
        log_message(in, fmi2Error, "logStatusError",                                      \
                    "%s: refused after an earlier fmi2Fatal (only fmi2FreeInstance is allowed)", \
                    function);                                                            \
        return fmi2Error;                                                                 \
    }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *in;
    char why[8192] = "";
    int ok;
    PyGILState_STATE gil;
    if (!functions) return NULL;
    in = (Instance *)pool_take(&instance_pool);
    if (!in) return NULL;
    in->callbacks = *functions;
    in->instance_name = strdup(instanceName ? instanceName : "");
    in->guid = strdup(fmuGUID ? fmuGUID : "");
    in->logging_on = loggingOn != fmi2False;
    in->errors_always = !logger_is_fmpy_proxy(functions->logger);
    in->visible = visible != fmi2False;
    in->last_step_status = fmi2OK;
    if (!in->instance_name || !in->guid) {
        free_instance_memory(in);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        log_message(in, fmi2Error, "logStatusError", "fmi2Instantiate: fmuType %d is neither fmi2ModelExchange "
                    "nor fmi2CoSimulation", (int)fmuType);
        free_instance_memory(in);
        return NULL;
    }
    in->model_exchange = fmuType == fmi2ModelExchange; /* accepted or refused by the bootstrap */
    in->resources = fmuResourceLocation && *fmuResourceLocation ? uri_to_path(fmuResourceLocation) : NULL;
    if (!in->resources) in->resources = resources_beside_library();
    if (!in->resources) {
        log_message(in, fmi2Error, "logStatusError",
                    "fmi2Instantiate: resource location '%s' is not a file: URI",
                    fmuResourceLocation ? fmuResourceLocation : "(null)");
        free_instance_memory(in);
        return NULL;
    }
    if (!ensure_python(in->resources, why, sizeof why)) {
        log_message(in, fmi2Error, "logStatusError", "fmi2Instantiate: %s", why);
        free_instance_memory(in);
        return NULL;
    }
    gil = enter_python();
    ok = create_slave(in);
    leave_python(gil);
    if (!ok) {
        free_instance_memory(in);
        return NULL;
    }
    pool_publish(&instance_pool, &in->slot);
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = find_instance(c);
    PyGILState_STATE gil;
    PyObject *flush;
    /* unknown, or freed already (also by another thread just now): ignored */
    if (!in || !pool_retire(&instance_pool, &in->slot)) return;
    if (!p_Py_IsInitialized()) {
        /* a Python host already finalized its interpreter (freeing at exit):
         * the Python objects went with it */
        free_states_of(in, 0);
        free_instance_memory(in);
        return;
    }
    gil = enter_python();
    free_states_of(in, 1);
    release_slave(in);
    flush = bootstrap_function("flush");
    if (flush) {
        PyObject *result = call(flush, NULL, 0);
        if (result) p_Py_DecRef(result);
        else p_PyErr_Clear();
    }
    leave_python(gil);
    free_instance_memory(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    size_t i;
    int j;
    CHECK_INSTANCE(c, "fmi2SetDebugLogging")
    in->logging_on = loggingOn != fmi2False;
    if (nCategories == 0) {
        for (j = 0; j < in->n_categories; ++j) in->category_on[j] = in->logging_on;
        return fmi2OK;
    }
    for (i = 0; i < nCategories; ++i) {
        int found = 0;
        for (j = 0; categories && categories[i] && j < in->n_categories; ++j)
            if (strcmp(in->categories[j], categories[i]) == 0) {
                in->category_on[j] = loggingOn != fmi2False;
                found = 1;
            }
        if (!found) {
            log_message(in, fmi2Error, "logStatusError",
                        "fmi2SetDebugLogging: unknown log category '%s' (see LogCategories in the modelDescription)",
                        categories && categories[i] ? categories[i] : "(null)");
            return fmi2Error;
        }
    }
    if (loggingOn) in->logging_on = 1;
    return fmi2OK;
}

static fmi2Status call_method(Instance *in, const char *name, PyObject *const *args, size_t nargs,
                              const char *function) {
    PyObject *method, *result;
    in->cache_valid = 0; /* setup, initialization, terminate, a restored state: not the last doStep's */
    if (!flush_inputs(in)) return python_failed(in, function);
    method = p_PyObject_GetAttrString(in->slave, name);
    result = method ? call(method, args, nargs) : NULL;
    if (method) p_Py_DecRef(method);
    return finish(in, result, function);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    PyGILState_STATE gil;
    PyObject *args[3];
    fmi2Status status;
    int i;
    CHECK_INSTANCE(c, "fmi2SetupExperiment")
    gil = enter_python();
    args[0] = p_PyFloat_FromDouble(startTime);
    args[1] = stopTimeDefined ? p_PyFloat_FromDouble(stopTime) : (p_Py_IncRef(py_none), py_none);
    args[2] = toleranceDefined ? p_PyFloat_FromDouble(tolerance) : (p_Py_IncRef(py_none), py_none);
    status = args[0] && args[1] && args[2] ? call_method(in, "setup_experiment", args, 3, "fmi2SetupExperiment")
                                           : python_failed(in, "fmi2SetupExperiment");
    for (i = 0; i < 3; ++i)
        if (args[i]) p_Py_DecRef(args[i]);
    in->last_successful_time = startTime;
    leave_python(gil);
    return status;
}

static fmi2Status call_no_args(fmi2Component c, const char *name, const char *function) {
    PyGILState_STATE gil;
    fmi2Status status;
    CHECK_INSTANCE(c, function)
    gil = enter_python();
    status = call_method(in, name, NULL, 0, function);
    leave_python(gil);
    return status;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return call_no_args(c, "enter_initialization_mode", "fmi2EnterInitializationMode");
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return call_no_args(c, "exit_initialization_mode", "fmi2ExitInitializationMode");
}
fmi2Status fmi2Terminate(fmi2Component c) { return call_no_args(c, "terminate", "fmi2Terminate"); }

fmi2Status fmi2Reset(fmi2Component c) {
    PyGILState_STATE gil;
    int ok;
    CHECK_INSTANCE(c, "fmi2Reset")
    gil = enter_python();
    release_slave(in);
    ok = create_slave(in);
    leave_python(gil);
    if (!ok) {
        in->fatal = 1; /* no Python object left to work with */
        return fmi2Fatal;
    }
    in->last_step_status = fmi2OK;
    in->last_successful_time = 0.0;
    return fmi2OK;
}

/* ------------------------------------------------------------------ get and set */
static int check_references(Instance *in, const fmi2ValueReference vr[], size_t nvr, VarType type,
                            const char *function) {
    static const char *names[] = {['R'] = "Real", ['I'] = "Integer", ['B'] = "Boolean", ['S'] = "String"};
    size_t i;
    if (nvr > 0 && !vr) {
        log_message(in, fmi2Error, "logStatusError", "%s: value reference array is NULL", function);
        return 0;
    }
    for (i = 0; i < nvr; ++i) {
        if (vr[i] >= in->n_vars || in->types[vr[i]] != (char)type) {
            log_message(in, fmi2Error, "logStatusError",
                        "%s: value reference %u is not a %s variable of this FMU (it has %zu variables)",
                        function, (unsigned)vr[i], names[type], in->n_vars);
            return 0;
        }
    }
    return 1;
}

static PyObject *reference_tuple(const fmi2ValueReference vr[], size_t nvr) {
    PyObject *t = p_PyTuple_New((Py_ssize_t)nvr);
    size_t i;
    for (i = 0; t && i < nvr; ++i) {
        PyObject *v = p_PyLong_FromUnsignedLong(vr[i]);
        if (!v || p_PyTuple_SetItem(t, (Py_ssize_t)i, v) != 0) {
            p_Py_DecRef(t);
            return NULL;
        }
    }
    return t;
}

typedef PyObject *(*ToPython)(const void *values, size_t i);
static PyObject *real_to_py(const void *v, size_t i) { return p_PyFloat_FromDouble(((const fmi2Real *)v)[i]); }
static PyObject *int_to_py(const void *v, size_t i) { return p_PyLong_FromLong(((const fmi2Integer *)v)[i]); }
static PyObject *bool_to_py(const void *v, size_t i) { return p_PyBool_FromLong(((const fmi2Boolean *)v)[i]); }
static PyObject *str_to_py(const void *v, size_t i) {
    const char *s = ((const fmi2String *)v)[i];
    return p_PyUnicode_FromString(s ? s : "");
}

static fmi2Status set_values(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const void *values,
                             VarType type, ToPython convert, const char *function) {
    PyGILState_STATE gil;
    PyObject *args[2], *method;
    fmi2Status status;
    size_t i;
    CHECK_INSTANCE(c, function)
    if (!check_references(in, vr, nvr, type, function)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (!values) {
        log_message(in, fmi2Error, "logStatusError", "%s: value array is NULL", function);
        return fmi2Error;
    }
    if (type == TYPE_REAL && in->cache_valid) {
        /* stepping: an accepted tuple's values, all finite and in range, are buffered */
        int k = find_tuple(in, vr, nvr);
        if (k >= 0 && in->tuples[k].names && (in->pending < 0 || in->pending == k)) {
            const InputTuple *t = &in->tuples[k];
            const fmi2Real *v = values;
            for (i = 0; i < nvr; ++i)
                if (!(isfinite(v[i]) && t->low[i] <= v[i] && v[i] <= t->high[i])) break;
            if (i == nvr) {
                memcpy(t->values, v, nvr * sizeof *v);
                in->pending = k;
                return fmi2OK;
            }
        }
    }
    method = type == TYPE_REAL ? in->m_set_real : type == TYPE_INTEGER ? in->m_set_integer
           : type == TYPE_BOOLEAN ? in->m_set_boolean : in->m_set_string;
    gil = enter_python();
    if (!flush_inputs(in)) {
        status = python_failed(in, function);
        leave_python(gil);
        return status;
    }
    args[0] = reference_tuple(vr, nvr);
    args[1] = p_PyTuple_New((Py_ssize_t)nvr);
    for (i = 0; args[1] && i < nvr; ++i) {
        PyObject *v = convert(values, i);
        if (!v || p_PyTuple_SetItem(args[1], (Py_ssize_t)i, v) != 0) {
            p_Py_DecRef(args[1]);
            args[1] = NULL;
        }
    }
    status = args[0] && args[1] ? finish(in, call(method, args, 2), function) : python_failed(in, function);
    if (status == fmi2OK && type == TYPE_REAL && in->cache_valid && !remember_tuple(in, vr, nvr, args[0]))
        status = python_failed(in, function);
    if (args[0]) p_Py_DecRef(args[0]);
    if (args[1]) p_Py_DecRef(args[1]);
    leave_python(gil);
    return status;
}

/* Calls get_<type>(vrs) and hands each returned item to `store`
 * (returns 0 on a Python error). */
typedef int (*FromPython)(Instance *in, PyObject *item, void *values, size_t i);
static int real_from_py(Instance *in, PyObject *o, void *v, size_t i) {
    (void)in;
    ((fmi2Real *)v)[i] = p_PyFloat_AsDouble(o);
    return !p_PyErr_Occurred();
}
static int int_from_py(Instance *in, PyObject *o, void *v, size_t i) {
    (void)in;
    ((fmi2Integer *)v)[i] = (fmi2Integer)p_PyLong_AsLong(o);
    return !p_PyErr_Occurred();
}
static int bool_from_py(Instance *in, PyObject *o, void *v, size_t i) {
    int truth = p_PyObject_IsTrue(o);
    (void)in;
    ((fmi2Boolean *)v)[i] = truth > 0 ? fmi2True : fmi2False;
    return truth >= 0;
}
static int str_from_py(Instance *in, PyObject *o, void *v, size_t i) {
    /* the returned pointer stays valid until the next fmi2GetString (in->strings) */
    PyObject *s = p_PyObject_Str(o);
    const char *utf8 = s ? p_PyUnicode_AsUTF8(s) : NULL;
    if (utf8 && p_PyList_Append(in->strings, s) == 0) ((fmi2String *)v)[i] = utf8;
    else utf8 = NULL;
    if (s) p_Py_DecRef(s);
    return utf8 != NULL;
}

static fmi2Status get_values(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, void *values,
                             VarType type, FromPython store, const char *function) {
    PyGILState_STATE gil;
    PyObject *refs, *result = NULL, *fast = NULL, *method;
    fmi2Status status = fmi2OK;
    size_t i;
    CHECK_INSTANCE(c, function)
    if (!check_references(in, vr, nvr, type, function)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (!values) {
        log_message(in, fmi2Error, "logStatusError", "%s: value array is NULL", function);
        return fmi2Error;
    }
    if ((type == TYPE_REAL || type == TYPE_BOOLEAN) && in->cache_valid) {
        /* stepping: held outputs only are the values the last doStep returned */
        for (i = 0; i < nvr && in->held[vr[i]]; ++i) {
        }
        if (i == nvr && type == TYPE_REAL) {
            for (i = 0; i < nvr; ++i) ((fmi2Real *)values)[i] = in->cache[vr[i]];
            return fmi2OK;
        }
        if (i == nvr) {
            for (i = 0; i < nvr; ++i) ((fmi2Boolean *)values)[i] = in->cache[vr[i]] != 0.0 ? fmi2True : fmi2False;
            return fmi2OK;
        }
    }
    method = type == TYPE_REAL ? in->m_get_real : type == TYPE_INTEGER ? in->m_get_integer
           : type == TYPE_BOOLEAN ? in->m_get_boolean : in->m_get_string;
    gil = enter_python();
    if (!flush_inputs(in)) {
        status = python_failed(in, function);
        leave_python(gil);
        return status;
    }
    if (type == TYPE_STRING && p_PyList_SetSlice(in->strings, 0, p_PyList_Size(in->strings), NULL) != 0)
        p_PyErr_Clear();
    refs = reference_tuple(vr, nvr);
    if (refs) result = call(method, &refs, 1);
    if (result) fast = p_PySequence_Fast(result, "get_* must return a sequence");
    if (fast && (size_t)PySequence_Fast_GET_SIZE(fast) != nvr) {
        log_message(in, fmi2Fatal, "logStatusFatal", "%s: the FMU returned %zd values for %zu references",
                    function, PySequence_Fast_GET_SIZE(fast), nvr);
        in->fatal = 1;
        status = fmi2Fatal;
    } else if (fast) {
        PyObject **items = PySequence_Fast_ITEMS(fast);
        for (i = 0; i < nvr; ++i)
            if (!store(in, items[i], values, i)) break;
        status = i == nvr ? fmi2OK : python_failed(in, function);
    } else {
        status = python_failed(in, function);
    }
    if (status == fmi2OK) drain_log(in);
    if (fast) p_Py_DecRef(fast);
    if (result) p_Py_DecRef(result);
    if (refs) p_Py_DecRef(refs);
    leave_python(gil);
    return status;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return get_values(c, vr, nvr, value, TYPE_REAL, real_from_py, "fmi2GetReal");
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return get_values(c, vr, nvr, value, TYPE_INTEGER, int_from_py, "fmi2GetInteger");
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return get_values(c, vr, nvr, value, TYPE_BOOLEAN, bool_from_py, "fmi2GetBoolean");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return get_values(c, vr, nvr, (void *)value, TYPE_STRING, str_from_py, "fmi2GetString");
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return set_values(c, vr, nvr, value, TYPE_REAL, real_to_py, "fmi2SetReal");
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return set_values(c, vr, nvr, value, TYPE_INTEGER, int_to_py, "fmi2SetInteger");
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return set_values(c, vr, nvr, value, TYPE_BOOLEAN, bool_to_py, "fmi2SetBoolean");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    return set_values(c, vr, nvr, (const void *)value, TYPE_STRING, str_to_py, "fmi2SetString");
}

/* ------------------------------------------------------------------ stepping */
/* doStep through the fast path: one Python call, _fmi2_step(t, h, names,
 * values), with the buffered inputs (or None, None); it returns the held
 * outputs (then the time), kept in cache[].  GIL held. */
static fmi2Status fast_step(Instance *in, fmi2Real t, fmi2Real h) {
    PyObject *args[4], *result = NULL, *fast = NULL, *values = NULL;
    InputTuple *pending = in->pending >= 0 ? &in->tuples[in->pending] : NULL;
    fmi2Status status = fmi2OK;
    size_t i;
    in->cache_valid = 0;
    in->pending = -1; /* handed over now (or lost with an error) */
    if (pending) {
        values = p_PyTuple_New((Py_ssize_t)pending->n);
        for (i = 0; values && i < pending->n; ++i) {
            PyObject *v = p_PyFloat_FromDouble(pending->values[i]);
            if (!v || p_PyTuple_SetItem(values, (Py_ssize_t)i, v) != 0) {
                p_Py_DecRef(values);
                values = NULL;
            }
        }
    }
    args[0] = p_PyFloat_FromDouble(t);
    args[1] = p_PyFloat_FromDouble(h);
    args[2] = pending ? pending->names : py_none;
    args[3] = pending ? values : py_none;
    if (args[0] && args[1] && args[3]) result = call(in->m_fast_step, args, 4);
    if (args[0]) p_Py_DecRef(args[0]);
    if (args[1]) p_Py_DecRef(args[1]);
    if (values) p_Py_DecRef(values);
    if (!result) return python_failed(in, "fmi2DoStep");
    if (result == py_none) { /* declined */
        p_Py_DecRef(result);
        drain_log(in);
        return fmi2Discard;
    }
    fast = p_PySequence_Fast(result, "_fmi2_step() must return the held outputs");
    p_Py_DecRef(result);
    if (!fast) return python_failed(in, "fmi2DoStep");
    if ((size_t)PySequence_Fast_GET_SIZE(fast) < in->n_held) {
        log_message(in, fmi2Fatal, "logStatusFatal", "fmi2DoStep: the FMU returned %zd values for %zu held outputs",
                    PySequence_Fast_GET_SIZE(fast), in->n_held);
        in->fatal = 1;
        status = fmi2Fatal;
    } else {
        PyObject **items = PySequence_Fast_ITEMS(fast);
        int truth = 0;
        for (i = 0; i < in->n_held && truth >= 0; ++i) {
            fmi2ValueReference vr = in->held_vrs[i];
            if (in->types[vr] == TYPE_REAL) {
                in->cache[vr] = p_PyFloat_AsDouble(items[i]);
            } else { /* Boolean: its truth, as get_boolean's bool() */
                truth = p_PyObject_IsTrue(items[i]);
                in->cache[vr] = truth > 0 ? 1.0 : 0.0;
            }
        }
        if (truth < 0 || p_PyErr_Occurred()) {
            status = python_failed(in, "fmi2DoStep");
        } else {
            drain_log(in);
            in->cache_valid = 1;
        }
    }
    p_Py_DecRef(fast);
    return status;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    PyGILState_STATE gil;
    PyObject *args[2], *result = NULL;
    fmi2Status status;
    CHECK_INSTANCE(c, "fmi2DoStep")
    (void)noSetFMUStatePriorToCurrentPoint;
    if (in->model_exchange) {
        log_text(in, fmi2Error, "logStatusError", "fmi2DoStep: this instance is Model Exchange (fmuType "
                 "fmi2ModelExchange): the host integrates it, there is no doStep");
        return fmi2Error;
    }
    gil = enter_python();
    if (in->m_fast_step) {
        status = fast_step(in, currentCommunicationPoint, communicationStepSize);
        if (status == fmi2OK) in->last_successful_time = currentCommunicationPoint + communicationStepSize;
        leave_python(gil);
        in->last_step_status = status;
        return status;
    }
    args[0] = p_PyFloat_FromDouble(currentCommunicationPoint);
    args[1] = p_PyFloat_FromDouble(communicationStepSize);
    if (args[0] && args[1]) result = call(in->m_do_step, args, 2);
    if (!result) {
        status = python_failed(in, "fmi2DoStep");
    } else {
        int accepted = p_PyObject_IsTrue(result);
        p_Py_DecRef(result);
        if (accepted < 0) {
            status = python_failed(in, "fmi2DoStep");
        } else {
            drain_log(in);
            status = accepted ? fmi2OK : fmi2Discard;
            if (accepted) in->last_successful_time = currentCommunicationPoint + communicationStepSize;
        }
    }
    if (args[0]) p_Py_DecRef(args[0]);
    if (args[1]) p_Py_DecRef(args[1]);
    leave_python(gil);
    in->last_step_status = status;
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    CHECK_INSTANCE(c, "fmi2CancelStep")
    log_text(in, fmi2Error, "logStatusError",
             "fmi2CancelStep: not supported (doStep is synchronous: canRunAsynchronuously=false)");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    CHECK_INSTANCE(c, "fmi2GetStatus")
    if (s == fmi2DoStepStatus && value) {
        *value = in->last_step_status;
        return fmi2OK;
    }
    log_text(in, fmi2Error, "logStatusError",
             "fmi2GetStatus: only fmi2DoStepStatus is available (doStep is synchronous: no pending status)");
    return fmi2Error;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_INSTANCE(c, "fmi2GetRealStatus")
    if (s == fmi2LastSuccessfulTime && value) {
        *value = in->last_successful_time;
        return fmi2OK;
    }
    log_text(in, fmi2Error, "logStatusError", "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
    return fmi2Error;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    CHECK_INSTANCE(c, "fmi2GetIntegerStatus")
    (void)s;
    (void)value;
    log_text(in, fmi2Error, "logStatusError", "fmi2GetIntegerStatus: FMI 2.0 defines no Integer status");
    return fmi2Error;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_INSTANCE(c, "fmi2GetBooleanStatus")
    if (s == fmi2Terminated && value) {
        /* the slave never asks to end the simulation (do_step declining is fmi2Discard) */
        *value = fmi2False;
        return fmi2OK;
    }
    log_text(in, fmi2Error, "logStatusError", "fmi2GetBooleanStatus: only fmi2Terminated is available");
    return fmi2Error;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    CHECK_INSTANCE(c, "fmi2GetStringStatus")
    (void)value;
    (void)s;
    log_text(in, fmi2Error, "logStatusError",
             "fmi2GetStringStatus: fmi2PendingStatus is not available (doStep is synchronous)");
    return fmi2Error;
}

/* ------------------------------------------------------------------ FMU state */
/* An fmi2FMUstate is a State (known pointers, above) holding the slave's
 * state object (its _get_fmu_state or _fmu_state_from_bytes).  A state is
 * used only by instances of its owner's FMU (the same GUID); any other, or a
 * pointer that is no live State, is refused with one line (issue 23 items 13
 * and 14).  Serialized, a state is a header naming the FMU and the build,
 * then the slave's bytes (_fmu_state_to_bytes):
 *
 *     "fmi2_python FMU state 1\n" "guid=<GUID>\n" "build=<build hash>\n" "\n" <bytes>
 *
 * GUID: the FMU's (pythonfmu makes a new one with every build); build hash:
 * the binary's (tooling.native.fingerprint, passed as -DFMI2_PYTHON_BUILD).
 * fmi2DeSerializeFMUstate refuses bytes without that header, or of another
 * FMU or build, naming both. */
#ifndef FMI2_PYTHON_BUILD
#define FMI2_PYTHON_BUILD "unrecorded" /* compiled outside tooling/native.py */
#endif
#define STATE_MAGIC "fmi2_python FMU state 1\n"
#define SHOWN_FIELD 100 /* at most this many bytes of a foreign header field are logged */

/* The live state `s` of this instance's FMU, or NULL (logged). */
static State *known_state(Instance *in, fmi2FMUstate s, const char *function) {
    State *state = find_state(s);
    if (!state) {
        log_message(in, fmi2Error, "logStatusError",
                    "%s: %p is not a live FMU state of this FMU's binary (one that its fmi2GetFMUstate or "
                    "fmi2DeSerializeFMUstate made and fmi2FreeFMUstate did not free): refused",
                    function, s);
        return NULL;
    }
    if (strcmp(state->owner->guid, in->guid) != 0) {
        log_message(in, fmi2Error, "logStatusError",
                    "%s: the FMU state is of the FMU with GUID %s, this instance is of the FMU with GUID %s: "
                    "refused", function, state->owner->guid, in->guid);
        return NULL;
    }
    return state;
}

/* Release a state's Python objects: GIL held. */
static void clear_state(State *state) {
    if (state->value) p_Py_DecRef(state->value);
    if (state->bytes) p_Py_DecRef(state->bytes);
    state->value = state->bytes = NULL;
}

/* Store `value` (consumed) in *FMUstate: a new state, or (FMI 2.0) the
 * non-NULL one given, overwritten, which becomes this instance's.  GIL held. */
static fmi2Status store_state(Instance *in, fmi2FMUstate *FMUstate, PyObject *value, const char *function) {
    State *state = *FMUstate ? known_state(in, *FMUstate, function) : (State *)pool_take(&state_pool);
    if (!state) {
        if (!*FMUstate) log_message(in, fmi2Error, "logStatusError", "%s: out of memory", function);
        p_Py_DecRef(value);
        return fmi2Error;
    }
    if (*FMUstate) {
        clear_state(state);
        pthread_mutex_lock(&state_pool.lock);
        state->owner = in;
        pthread_mutex_unlock(&state_pool.lock);
        state->value = value;
        return fmi2OK;
    }
    state->owner = in;
    state->value = value;
    pool_publish(&state_pool, &state->slot);
    *FMUstate = state;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    PyGILState_STATE gil;
    PyObject *method, *value;
    fmi2Status status;
    CHECK_INSTANCE(c, "fmi2GetFMUstate")
    if (!FMUstate) return fmi2Error;
    if (*FMUstate && !known_state(in, *FMUstate, "fmi2GetFMUstate")) return fmi2Error;
    gil = enter_python();
    method = flush_inputs(in) ? p_PyObject_GetAttrString(in->slave, "_get_fmu_state") : NULL;
    value = method ? call(method, NULL, 0) : NULL;
    if (method) p_Py_DecRef(method);
    if (!value) {
        status = python_failed(in, "fmi2GetFMUstate");
    } else {
        drain_log(in);
        status = store_state(in, FMUstate, value, "fmi2GetFMUstate");
    }
    leave_python(gil);
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    PyGILState_STATE gil;
    State *state;
    fmi2Status status;
    CHECK_INSTANCE(c, "fmi2SetFMUstate")
    if (!FMUstate) {
        log_text(in, fmi2Error, "logStatusError", "fmi2SetFMUstate: the FMU state is NULL");
        return fmi2Error;
    }
    if (!(state = known_state(in, FMUstate, "fmi2SetFMUstate"))) return fmi2Error;
    gil = enter_python();
    status = call_method(in, "_set_fmu_state", &state->value, 1, "fmi2SetFMUstate");
    leave_python(gil);
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    PyGILState_STATE gil;
    State *state;
    CHECK_INSTANCE(c, "fmi2FreeFMUstate")
    if (!FMUstate || !*FMUstate) return fmi2OK;
    if (!(state = known_state(in, *FMUstate, "fmi2FreeFMUstate"))) return fmi2Error;
    if (!pool_retire(&state_pool, &state->slot)) return fmi2Error; /* freed by another thread just now */
    gil = enter_python();
    clear_state(state);
    leave_python(gil);
    pool_give_back(&state_pool, &state->slot);
    *FMUstate = NULL;
    return fmi2OK;
}

/* The serialized state (header and the slave's bytes), cached in the state
 * for the Size/Serialize pair: GIL held. */
static PyObject *state_bytes(Instance *in, State *state, const char *function, fmi2Status *status) {
    PyObject *method, *payload, *bytes = NULL;
    char *data, *buffer;
    Py_ssize_t n;
    size_t header;
    if (state->bytes) return state->bytes;
    method = p_PyObject_GetAttrString(in->slave, "_fmu_state_to_bytes");
    payload = method ? call(method, &state->value, 1) : NULL;
    if (method) p_Py_DecRef(method);
    if (!payload || p_PyBytes_AsStringAndSize(payload, &data, &n) != 0) {
        if (payload) p_Py_DecRef(payload);
        *status = python_failed(in, function);
        return NULL;
    }
    drain_log(in);
    header = strlen(STATE_MAGIC) + strlen("guid=\nbuild=\n\n") + strlen(in->guid) + strlen(FMI2_PYTHON_BUILD);
    buffer = malloc(header + (size_t)n + 1);
    if (buffer) {
        sprintf(buffer, "%sguid=%s\nbuild=%s\n\n", STATE_MAGIC, in->guid, FMI2_PYTHON_BUILD);
        memcpy(buffer + header, data, (size_t)n);
        bytes = p_PyBytes_FromStringAndSize(buffer, (Py_ssize_t)(header + (size_t)n));
        free(buffer);
    }
    p_Py_DecRef(payload);
    if (!bytes && p_PyErr_Occurred()) {
        *status = python_failed(in, function);
    } else if (!bytes) {
        log_message(in, fmi2Error, "logStatusError", "%s: out of memory", function);
        *status = fmi2Error;
    }
    if (!bytes) return NULL;
    state->bytes = bytes;
    return bytes;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    PyGILState_STATE gil;
    PyObject *bytes;
    State *state;
    fmi2Status status = fmi2OK;
    char *data;
    Py_ssize_t n;
    CHECK_INSTANCE(c, "fmi2SerializedFMUstateSize")
    if (!FMUstate || !size) return fmi2Error;
    if (!(state = known_state(in, FMUstate, "fmi2SerializedFMUstateSize"))) return fmi2Error;
    gil = enter_python();
    bytes = state_bytes(in, state, "fmi2SerializedFMUstateSize", &status);
    if (bytes && p_PyBytes_AsStringAndSize(bytes, &data, &n) == 0) *size = (size_t)n;
    else if (bytes) status = python_failed(in, "fmi2SerializedFMUstateSize");
    leave_python(gil);
    return status;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    PyGILState_STATE gil;
    PyObject *bytes;
    State *state;
    fmi2Status status = fmi2OK;
    char *data;
    Py_ssize_t n;
    CHECK_INSTANCE(c, "fmi2SerializeFMUstate")
    if (!FMUstate || !serializedState) return fmi2Error;
    if (!(state = known_state(in, FMUstate, "fmi2SerializeFMUstate"))) return fmi2Error;
    gil = enter_python();
    bytes = state_bytes(in, state, "fmi2SerializeFMUstate", &status);
    if (bytes && p_PyBytes_AsStringAndSize(bytes, &data, &n) == 0) {
        if ((size_t)n > size) {
            log_message(in, fmi2Error, "logStatusError",
                        "fmi2SerializeFMUstate: buffer of %zu bytes is too small for the state (%zd bytes)",
                        size, n);
            status = fmi2Error;
        } else {
            memcpy(serializedState, data, (size_t)n);
        }
    } else if (bytes) {
        status = python_failed(in, "fmi2SerializeFMUstate");
    }
    leave_python(gil);
    return status;
}

/* "<key><value>\n" at *at (before end): the value and its length, *at moved
 * past the line; NULL if the line is not there. */
static const char *header_field(const char **at, const char *end, const char *key, size_t *n) {
    size_t k = strlen(key);
    const char *value = *at, *newline;
    if ((size_t)(end - value) < k || memcmp(value, key, k) != 0) return NULL;
    value += k;
    newline = memchr(value, '\n', (size_t)(end - value));
    if (!newline) return NULL;
    *n = (size_t)(newline - value);
    *at = newline + 1;
    return value;
}

static int field_is(const char *field, size_t n, const char *expected) {
    return n == strlen(expected) && memcmp(field, expected, n) == 0;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    PyGILState_STATE gil;
    PyObject *method, *bytes, *value = NULL;
    fmi2Status status;
    const char *at = serializedState, *end = serializedState + size, *guid = NULL, *build = NULL;
    size_t guid_n = 0, build_n = 0, magic = strlen(STATE_MAGIC);
    CHECK_INSTANCE(c, "fmi2DeSerializeFMUstate")
    if (!serializedState || !FMUstate) return fmi2Error;
    if (*FMUstate && !known_state(in, *FMUstate, "fmi2DeSerializeFMUstate")) return fmi2Error;
    if (size >= magic && memcmp(at, STATE_MAGIC, magic) == 0) {
        at += magic;
        guid = header_field(&at, end, "guid=", &guid_n);
        build = guid ? header_field(&at, end, "build=", &build_n) : NULL;
    }
    if (!build || at == end || *at++ != '\n') {
        log_message(in, fmi2Error, "logStatusError",
                    "fmi2DeSerializeFMUstate: the %zu bytes are not an FMU state serialized by this project's "
                    "binary (no '%.*s' header naming the FMU's GUID and build): refused",
                    size, (int)(magic - 1), STATE_MAGIC);
        return fmi2Error;
    }
    if (!field_is(guid, guid_n, in->guid) || !field_is(build, build_n, FMI2_PYTHON_BUILD)) {
        log_message(in, fmi2Error, "logStatusError",
                    "fmi2DeSerializeFMUstate: the state was saved by the FMU with GUID %.*s (binary build %.*s), "
                    "this is the FMU with GUID %s (binary build %s): a state is restored only by the FMU and "
                    "build that saved it",
                    (int)(guid_n < SHOWN_FIELD ? guid_n : SHOWN_FIELD), guid,
                    (int)(build_n < SHOWN_FIELD ? build_n : SHOWN_FIELD), build, in->guid, FMI2_PYTHON_BUILD);
        return fmi2Error;
    }
    gil = enter_python();
    bytes = p_PyBytes_FromStringAndSize(at, (Py_ssize_t)(end - at));
    method = p_PyObject_GetAttrString(in->slave, "_fmu_state_from_bytes");
    if (bytes && method) value = call(method, &bytes, 1);
    if (method) p_Py_DecRef(method);
    if (bytes) p_Py_DecRef(bytes);
    if (!value) {
        status = python_failed(in, "fmi2DeSerializeFMUstate");
    } else {
        drain_log(in);
        status = store_state(in, FMUstate, value, "fmi2DeSerializeFMUstate");
    }
    leave_python(gil);
    return status;
}

/* ------------------------------------------------------------------ Model Exchange */
/* An instance of fmuType fmi2ModelExchange (FMI 2.0 chapter 3; the class is a
 * fmu_common.model_exchange.ModelExchangeFmu, which the bootstrap checked).
 * Each function is one call of the slave's _me_* method: the state checks,
 * the count checks (nx, ni) and every message are Python's; here only the
 * arguments and results cross.  On an instance of fmuType fmi2CoSimulation
 * they are refused in one line. */
#define CHECK_MODEL_EXCHANGE(in, function)                                                     \
    if (!(in)->model_exchange) {                                                               \
        log_message(in, fmi2Error, "logStatusError", "%s: this instance is co-simulation (fmuType " \
                    "fmi2CoSimulation); Model Exchange functions need fmi2ModelExchange", function); \
        return fmi2Error;                                                                      \
    }

/* The sequence of exactly n items the slave's method `name` returns (new
 * reference), or NULL with *status set (logged).  GIL held. */
static PyObject *call_for_sequence(Instance *in, const char *name, PyObject *const *args, size_t nargs, size_t n,
                                   const char *function, fmi2Status *status) {
    PyObject *method, *result, *fast;
    in->cache_valid = 0;
    if (!flush_inputs(in)) {
        *status = python_failed(in, function);
        return NULL;
    }
    method = p_PyObject_GetAttrString(in->slave, name);
    result = method ? call(method, args, nargs) : NULL;
    if (method) p_Py_DecRef(method);
    fast = result ? p_PySequence_Fast(result, "the FMU must return a sequence") : NULL;
    if (result) p_Py_DecRef(result);
    if (!fast) {
        *status = python_failed(in, function);
        return NULL;
    }
    if ((size_t)PySequence_Fast_GET_SIZE(fast) != n) {
        log_message(in, fmi2Fatal, "logStatusFatal", "%s: the FMU returned %zd values for %zu", function,
                    PySequence_Fast_GET_SIZE(fast), n);
        in->fatal = 1;
        *status = fmi2Fatal;
        p_Py_DecRef(fast);
        return NULL;
    }
    drain_log(in);
    *status = fmi2OK;
    return fast;
}

/* The n floats the slave's method `name` returns, into out[].  GIL held. */
static fmi2Status call_for_reals(Instance *in, const char *name, PyObject *const *args, size_t nargs,
                                 fmi2Real out[], size_t n, const char *function) {
    fmi2Status status;
    PyObject *fast = call_for_sequence(in, name, args, nargs, n, function, &status);
    size_t i;
    if (!fast) return status;
    for (i = 0; i < n; ++i) out[i] = p_PyFloat_AsDouble(PySequence_Fast_ITEMS(fast)[i]);
    p_Py_DecRef(fast);
    return p_PyErr_Occurred() ? python_failed(in, function) : fmi2OK;
}

/* fmi2Get{ContinuousStates,Derivatives,NominalsOfContinuousStates,EventIndicators}:
 * method(n) returns n floats (Python refuses a wrong n). */
static fmi2Status get_vector(fmi2Component c, const char *name, fmi2Real out[], size_t n, const char *function) {
    PyGILState_STATE gil;
    PyObject *count;
    fmi2Status status;
    CHECK_INSTANCE(c, function)
    CHECK_MODEL_EXCHANGE(in, function)
    if (n > 0 && !out) {
        log_message(in, fmi2Error, "logStatusError", "%s: value array is NULL", function);
        return fmi2Error;
    }
    gil = enter_python();
    count = p_PyLong_FromUnsignedLong((unsigned long)n);
    status = count ? call_for_reals(in, name, &count, 1, out, n, function) : python_failed(in, function);
    if (count) p_Py_DecRef(count);
    leave_python(gil);
    return status;
}

/* A tuple of n floats (new reference), or NULL (a Python exception set). */
static PyObject *real_tuple(const fmi2Real values[], size_t n) {
    PyObject *t = p_PyTuple_New((Py_ssize_t)n);
    size_t i;
    for (i = 0; t && i < n; ++i) {
        PyObject *v = p_PyFloat_FromDouble(values[i]);
        if (!v || p_PyTuple_SetItem(t, (Py_ssize_t)i, v) != 0) {
            p_Py_DecRef(t);
            return NULL;
        }
    }
    return t;
}

static fmi2Status call_model_exchange(fmi2Component c, const char *name, const char *function) {
    PyGILState_STATE gil;
    fmi2Status status;
    CHECK_INSTANCE(c, function)
    CHECK_MODEL_EXCHANGE(in, function)
    gil = enter_python();
    status = call_method(in, name, NULL, 0, function);
    leave_python(gil);
    return status;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    PyGILState_STATE gil;
    PyObject *t;
    fmi2Status status;
    CHECK_INSTANCE(c, "fmi2SetTime")
    CHECK_MODEL_EXCHANGE(in, "fmi2SetTime")
    gil = enter_python();
    t = p_PyFloat_FromDouble(time);
    status = t ? call_method(in, "_me_set_time", &t, 1, "fmi2SetTime") : python_failed(in, "fmi2SetTime");
    if (t) p_Py_DecRef(t);
    leave_python(gil);
    return status;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    PyGILState_STATE gil;
    PyObject *values;
    fmi2Status status;
    CHECK_INSTANCE(c, "fmi2SetContinuousStates")
    CHECK_MODEL_EXCHANGE(in, "fmi2SetContinuousStates")
    if (nx > 0 && !x) {
        log_text(in, fmi2Error, "logStatusError", "fmi2SetContinuousStates: value array is NULL");
        return fmi2Error;
    }
    gil = enter_python();
    values = real_tuple(x, nx);
    status = values ? call_method(in, "_me_set_continuous_states", &values, 1, "fmi2SetContinuousStates")
                    : python_failed(in, "fmi2SetContinuousStates");
    if (values) p_Py_DecRef(values);
    leave_python(gil);
    return status;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return get_vector(c, "_me_get_continuous_states", x, nx, "fmi2GetContinuousStates");
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    return get_vector(c, "_me_get_derivatives", derivatives, nx, "fmi2GetDerivatives");
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    return get_vector(c, "_me_get_nominals", x_nominal, nx, "fmi2GetNominalsOfContinuousStates");
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    return get_vector(c, "_me_get_event_indicators", eventIndicators, ni, "fmi2GetEventIndicators");
}
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return call_model_exchange(c, "_me_enter_event_mode", "fmi2EnterEventMode");
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return call_model_exchange(c, "_me_enter_continuous_time_mode", "fmi2EnterContinuousTimeMode");
}

/* The truth of item i of `fast` into *flag; 0 on a Python error. */
static int flag_at(PyObject *fast, Py_ssize_t i, fmi2Boolean *flag) {
    int truth = p_PyObject_IsTrue(PySequence_Fast_ITEMS(fast)[i]);
    *flag = truth > 0 ? fmi2True : fmi2False;
    return truth >= 0;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    PyGILState_STATE gil;
    PyObject *fast;
    fmi2Status status;
    CHECK_INSTANCE(c, "fmi2NewDiscreteStates")
    CHECK_MODEL_EXCHANGE(in, "fmi2NewDiscreteStates")
    if (!info) {
        log_text(in, fmi2Error, "logStatusError", "fmi2NewDiscreteStates: fmi2EventInfo is NULL");
        return fmi2Error;
    }
    gil = enter_python();
    /* (newDiscreteStatesNeeded, terminateSimulation, nominalsOfContinuousStatesChanged,
     *  valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime) */
    fast = call_for_sequence(in, "_me_new_discrete_states", NULL, 0, 6, "fmi2NewDiscreteStates", &status);
    if (fast) {
        if (!flag_at(fast, 0, &info->newDiscreteStatesNeeded) || !flag_at(fast, 1, &info->terminateSimulation) ||
            !flag_at(fast, 2, &info->nominalsOfContinuousStatesChanged) ||
            !flag_at(fast, 3, &info->valuesOfContinuousStatesChanged) ||
            !flag_at(fast, 4, &info->nextEventTimeDefined))
            status = python_failed(in, "fmi2NewDiscreteStates");
        else if ((info->nextEventTime = p_PyFloat_AsDouble(PySequence_Fast_ITEMS(fast)[5])) == -1.0 &&
                 p_PyErr_Occurred())
            status = python_failed(in, "fmi2NewDiscreteStates");
        p_Py_DecRef(fast);
    }
    leave_python(gil);
    return status;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    PyGILState_STATE gil;
    PyObject *fast, *arg;
    fmi2Status status;
    CHECK_INSTANCE(c, "fmi2CompletedIntegratorStep")
    CHECK_MODEL_EXCHANGE(in, "fmi2CompletedIntegratorStep")
    if (!enterEventMode || !terminateSimulation) {
        log_text(in, fmi2Error, "logStatusError", "fmi2CompletedIntegratorStep: an output argument is NULL");
        return fmi2Error;
    }
    gil = enter_python();
    arg = p_PyBool_FromLong(noSetFMUStatePriorToCurrentPoint != fmi2False);
    fast = arg ? call_for_sequence(in, "_me_completed_integrator_step", &arg, 1, 2, "fmi2CompletedIntegratorStep",
                                   &status)
               : NULL;
    if (!arg) status = python_failed(in, "fmi2CompletedIntegratorStep");
    if (fast) {
        if (!flag_at(fast, 0, enterEventMode) || !flag_at(fast, 1, terminateSimulation))
            status = python_failed(in, "fmi2CompletedIntegratorStep");
        p_Py_DecRef(fast);
    }
    if (arg) p_Py_DecRef(arg);
    leave_python(gil);
    return status;
}

/* Model Exchange instances: the slave's exact Jacobian (_me_directional_derivative:
 * which unknowns and knowns it has, and the messages, are Python's).  A
 * co-simulation instance does not provide it (its CoSimulation element says
 * providesDirectionalDerivative="false"). */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    PyGILState_STATE gil;
    PyObject *args[3];
    fmi2Status status;
    int i;
    CHECK_INSTANCE(c, "fmi2GetDirectionalDerivative")
    if (!in->model_exchange) {
        log_text(in, fmi2Error, "logStatusError",
                 "fmi2GetDirectionalDerivative: not supported (providesDirectionalDerivative=false)");
        return fmi2Error;
    }
    if (!check_references(in, vUnknown_ref, nUnknown, TYPE_REAL, "fmi2GetDirectionalDerivative") ||
        !check_references(in, vKnown_ref, nKnown, TYPE_REAL, "fmi2GetDirectionalDerivative"))
        return fmi2Error;
    if ((nKnown > 0 && !dvKnown) || (nUnknown > 0 && !dvUnknown)) {
        log_text(in, fmi2Error, "logStatusError", "fmi2GetDirectionalDerivative: value array is NULL");
        return fmi2Error;
    }
    gil = enter_python();
    args[0] = reference_tuple(vUnknown_ref, nUnknown);
    args[1] = reference_tuple(vKnown_ref, nKnown);
    args[2] = real_tuple(dvKnown, nKnown);
    status = args[0] && args[1] && args[2]
                 ? call_for_reals(in, "_me_directional_derivative", args, 3, dvUnknown, nUnknown,
                                  "fmi2GetDirectionalDerivative")
                 : python_failed(in, "fmi2GetDirectionalDerivative");
    for (i = 0; i < 3; ++i)
        if (args[i]) p_Py_DecRef(args[i]);
    leave_python(gil);
    return status;
}

/* ------------------------------------------------------------------ not supported */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    CHECK_INSTANCE(c, "fmi2SetRealInputDerivatives")
    (void)vr; (void)nvr; (void)order; (void)value;
    log_text(in, fmi2Error, "logStatusError",
             "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs=false)");
    return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    CHECK_INSTANCE(c, "fmi2GetRealOutputDerivatives")
    (void)vr; (void)nvr; (void)order; (void)value;
    log_text(in, fmi2Error, "logStatusError",
             "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder=0)");
    return fmi2Error;
}
