/*
 * fmi2_python.h -- what the files of the project's FMI binary share (internal:
 * compiled into the binary only, never installed).
 *
 * The binary runs the FMU's Python class (a pythonfmu Fmi2Slave, the project's
 * FmuBase) in the process's Python interpreter, or in one it starts itself.
 * One job per file (docs/fmi-notes.md, "The binary's files"):
 *   python_host.c     the Python API bound at run time, finding a Python, starting it, the bootstrap
 *   instance.c        the instances and FMU states (known pointers), logging, the slave's
 *                     exception -> status, creating and releasing the slave
 *   fmi2_functions.c  the FMI 2.0 co-simulation functions: lifecycle, get and set, doStep, status
 *   fast_path.c       the stepping fast path
 *   fmu_state.c       fmi2GetFMUstate ... fmi2DeSerializeFMUstate
 *   model_exchange.c  the Model Exchange functions
 *   unsupported.c     the functions this binary refuses
 *   fmi3_*.c          the FMI 3.0 binary: the FMI 3.0 face of the same files
 *
 * One logger: Python raises, C logs.  An exception of the slave's refusal
 * class (fmu_common.base.FmuError) -> fmi2Error, its message logged once here
 * (category logStatusError); do_step returning False -> fmi2Discard; any other
 * exception -> fmi2Fatal with the traceback logged (logStatusFatal), after
 * which only fmi2FreeInstance is accepted.
 *
 * No Python symbol is linked: every Python function is called through a
 * pointer from dlsym (p_<name>, bound by python_host.c), and no macro that
 * touches a Python data symbol (Py_None, Py_INCREF/Py_DECREF, PyExc_*) is
 * used, because hosts such as FMI Library load FMUs with RTLD_NOW |
 * RTLD_LOCAL before any libpython exists.  Everything here but the fmi2
 * functions has hidden visibility (-fvisibility=hidden).
 */
#ifndef FMI2_PYTHON_H
#define FMI2_PYTHON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <pthread.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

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


#define DECLARE_POINTER(name) extern __typeof__(name) *p_##name;
PY_FUNCTIONS(DECLARE_POINTER)
#undef DECLARE_POINTER

extern PyObject *py_none;      /* None (the bootstrap's NONE), once Python is ready */

/* Bind to (or start) Python and run the bootstrap; once per copy of the
 * library.  0: not possible, the one-line reason in why[]. */
int ensure_python(const char *resources, char *why, size_t why_size);

/* A function of the bootstrap's namespace (borrowed), or NULL. */
PyObject *bootstrap_function(const char *name);

static inline PyObject *call(PyObject *callable, PyObject *const *args, size_t nargs) {
    return p_PyObject_VectorcallDict(callable, args, nargs, NULL);
}

/* Take the GIL.  A host thread that has no Python thread state gets one that
 * it keeps for the life of the process (PyGILState_Ensure would otherwise
 * create and destroy one per call: about 11 us). */
static inline PyGILState_STATE enter_python(void) {
    if (!p_PyGILState_GetThisThreadState()) {
        p_PyGILState_Ensure();
        p_PyEval_SaveThread();
    }
    return p_PyGILState_Ensure();
}

#define leave_python(gil) p_PyGILState_Release(gil)

/* ------------------------------------------------------------------ the instance */
typedef enum { TYPE_REAL = 'R', TYPE_INTEGER = 'I', TYPE_BOOLEAN = 'B', TYPE_STRING = 'S' } VarType;

/* One tuple of Real value references an fmi2SetReal named (the stepping fast
 * path).  names != NULL: the slave's binary_inputs accepted it, so
 * while stepping a call whose values are all finite and inside [low, high]
 * is buffered here and handed to binary_step with the next doStep; names ==
 * NULL: refused, always set through set_real. */
typedef struct {
    fmi2ValueReference *vrs;
    size_t n;
    double *low, *high, *values;
    PyObject *refs;                  /* vrs as a tuple of int (for set_real when flushed) */
    PyObject *names;                 /* tuple of the variables' names, or NULL: refused */
} InputTuple;

/* The stepping fast path's state (fast_path.c).  STEPPING: from a doStep
 * through binary_step that returned the held outputs (in cache[]) until the
 * next Python call that may change them or the slave's state
 * (stop_stepping); meanwhile reads of held outputs and accepted inputs need
 * no Python call.  NOT_STEPPING: every call is a Python call. */
typedef enum { NOT_STEPPING = 0, STEPPING = 1 } Stepping;
/* Instance.held[vr]: a held output, or a feedthrough one (valid while feed_valid). */
enum { HELD = 1, FEEDTHROUGH = 2 };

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
    /* The stepping fast path (docs/fmi-notes.md).  m_fast_step NULL: none
     * (a slave that is not an FmuBase, or one that changes how values are read). */
    PyObject *m_fast_step, *m_fast_inputs;   /* slave.binary_step, slave.binary_inputs */
    fmi2ValueReference *held_vrs;    /* the held Real outputs, in binary_step's order */
    size_t n_held;
    /* The feedthrough outputs (slave.binary_feedthrough_outputs(): computed
     * from the inputs, so held only until an input is set), in the order of
     * the tuple binary_step may append to the held outputs. */
    fmi2ValueReference *feed_vrs;
    size_t n_feed;
    int feed_valid;                  /* cache[] holds them: the last doStep's, no set since */
    unsigned char *held;             /* per value reference: HELD or FEEDTHROUGH, else 0 */
    fmi2Real *cache;                 /* per value reference: its value after the last doStep */
    Stepping stepping;               /* STEPPING: cache[] holds the held outputs (fast_path.c) */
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
/* A pointer the host passes as an fmi2Component or an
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
 * setReal; benchmarks/bench_fmi_binary.py --instructions).  Slots are handed out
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
typedef union { Instance in; char slot[INSTANCE_STRIDE]; } InstanceSlot;
typedef union { State state; char slot[STATE_STRIDE]; } StateSlot;
extern InstanceSlot first_instances[FIRST_SLOTS]; /* the first chunks (instance.c) */
extern StateSlot first_states[FIRST_SLOTS];
extern Pool instance_pool, state_pool;

/* The live slot at `offset` bytes into a chunk of slots of `stride` bytes, or NULL. */
static inline Slot *live_slot(const void *p, uintptr_t offset, size_t stride, unsigned long tag) {
    if (offset & (stride - 1)) return NULL;
    return __atomic_load_n(&((const Slot *)p)->tag, __ATOMIC_ACQUIRE) == tag ? (Slot *)p : NULL;
}

/* pool_find beyond the first chunk. */
Slot *pool_find_allocated(Pool *pool, const void *p, size_t stride, unsigned long tag);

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


/* A zeroed slot that is not live yet (pool_publish makes it so), or NULL: out of memory. */
Slot *pool_take(Pool *pool);
void pool_publish(Pool *pool, Slot *slot);
/* Make a live slot unknown; 0 if it was not live (freed already). */
int pool_retire(Pool *pool, Slot *slot);
/* Give back a slot that is not live (retired, or never published), once its contents are released. */
void pool_give_back(Pool *pool, Slot *slot);

/* ------------------------------------------------------------------ the instance and logging (instance.c) */
/* Every message goes through log_text: a category is always passed (NULL:
 * logAll), errors are forwarded whatever loggingOn says, '%' is escaped. */
void log_text(Instance *in, fmi2Status status, const char *category, const char *text);
void log_message(Instance *in, fmi2Status status, const char *category, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
/* Forward the messages the slave queued (GIL held). */
void drain_log(Instance *in);
/* The Python call failed: map its exception to a status and log it once (GIL held). */
fmi2Status python_failed(Instance *in, const char *function);

/* Create the Python slave (fmi2Instantiate, fmi2Reset), or release it: GIL held. */
int create_slave(Instance *in);
void release_slave(Instance *in);
/* The C memory of an instance that is not live; its slot goes back to the pool. */
void free_instance_memory(Instance *in);
/* Free the states of an instance being freed (with_python: GIL held, their objects released). */
void free_states_of(const Instance *in, int with_python);
/* Whether errors are forwarded with logging off (not to fmpy's logger proxy). */
int logger_is_fmpy_proxy(fmi2CallbackLogger logger);
/* The resources/ folder of a file: URI, or the one beside this library (fresh strings, or NULL). */
char *uri_to_path(const char *uri);
char *resources_beside_library(void);

/* ------------------------------------------------------------------ the pattern of every entry point */
/* Every fmi2 function starts with CHECK_INSTANCE: an unknown or freed
 * instance (known pointers, above) has no logger to say so; after fmi2Fatal
 * only fmi2FreeInstance is accepted. */
fmi2Status refused_after_fatal(Instance *in, const char *function);
#define CHECK_INSTANCE(c, function)                                 \
    Instance *in = find_instance(c);                                \
    if (!in) return fmi2Error;                                      \
    if (in->fatal) return refused_after_fatal(in, function);

/* And every Python call it makes is one begin/end pair:
 *
 *     Call k;
 *     if (begin_call(&k, in, "fmi2X", CALL_SEES_INPUTS)) {   the GIL; buffered inputs handed over
 *         result = checked(&k, call(method, args, n));       NULL: the exception is k.status (logged)
 *         ...
 *     }
 *     return end_call(&k);                                   the slave's messages, GIL released
 *
 * begin_call: CALL_PLAIN takes the GIL only (the call neither sees the
 * inputs nor changes the outputs, or it is doStep, which takes the buffered
 * inputs and ends stepping itself: fast_step); CALL_SEES_INPUTS first hands
 * the inputs the fast path buffered to set_real (the slave sees every value
 * in the host's order); CALL_CHANGES_STATE also ends stepping (the call may
 * change the outputs or the slave's state).  Its result: k.status == fmi2OK.
 * A failure (checked, failed) maps the Python exception to k.status once;
 * end_call forwards the messages the slave queued (unless the instance
 * became fatal), releases the GIL and returns k.status. */
typedef enum { CALL_PLAIN = 0, CALL_SEES_INPUTS = 1, CALL_CHANGES_STATE = 3 } CallKind;
typedef struct {
    Instance *in;
    const char *function;
    PyGILState_STATE gil;
    fmi2Status status;
} Call;

int begin_call(Call *k, Instance *in, const char *function, CallKind kind);

/* k->status from the Python exception set now (logged once); returns 0. */
static inline int failed(Call *k) {
    if (k->status == fmi2OK) k->status = python_failed(k->in, k->function);
    return 0;
}

/* `result` (a new reference, or NULL: a Python exception, mapped by failed). */
static inline PyObject *checked(Call *k, PyObject *result) {
    if (!result) failed(k);
    return result;
}

static inline fmi2Status end_call(Call *k) {
    if (!k->in->fatal) drain_log(k->in);
    leave_python(k->gil);
    return k->status;
}

/* Call the slave's method `name` (a Python exception: k->status) and drop its result. */
void call_method(Call *k, const char *name, PyObject *const *args, size_t nargs);

/* ------------------------------------------------------------------ shared by the FMI functions */
/* The value references are nvr of `type` (else logged: 0). */
int check_references(Instance *in, const fmi2ValueReference vr[], size_t nvr, VarType type, const char *function);
/* A tuple of ints / floats (new reference), or NULL (a Python exception set). */
PyObject *reference_tuple(const fmi2ValueReference vr[], size_t nvr);
PyObject *real_tuple(const fmi2Real values[], size_t n);
/* The sequence of exactly n items the slave's method `name` returns (new
 * reference), or NULL with k->status set (logged). */
PyObject *call_for_sequence(Call *k, const char *name, PyObject *const *args, size_t nargs, size_t n);

/* ------------------------------------------------------------------ the stepping fast path (fast_path.c) */
int setup_fast_path(Instance *in);
void release_fast_path(Instance *in);
void free_fast_path_memory(Instance *in);
/* Leave STEPPING: the next call may change the outputs or the state. */
static inline void stop_stepping(Instance *in) {
    in->stepping = NOT_STEPPING;
    in->feed_valid = 0;
}
/* Hand the buffered inputs to set_real: GIL held; 0 on a Python error. */
int flush_inputs(Instance *in);
/* The learnt tuple of exactly these references, or -1. */
static inline int find_tuple(const Instance *in, const fmi2ValueReference vr[], size_t nvr) {
    int i;
    for (i = 0; i < in->n_tuples; ++i)
        if (in->tuples[i].n == nvr && memcmp(in->tuples[i].vrs, vr, nvr * sizeof *vr) == 0) return i;
    return -1;
}

/* While stepping: answer a get of held outputs from the cache, or buffer an
 * accepted set; 1 if done so (no Python call), 0 if it must go to Python.
 * Inline: they are the whole of such an fmi2GetReal or fmi2SetReal
 * (benchmarks/bench_fmi_binary.py --instructions counts the instructions). */
static inline int fast_get(Instance *in, const fmi2ValueReference vr[], size_t nvr, void *values, VarType type) {
    size_t i;
    if (in->stepping != STEPPING || (type != TYPE_REAL && type != TYPE_BOOLEAN)) return 0;
    /* held outputs only are the values the last doStep returned; a
     * feedthrough output's too while no input was set since */
    for (i = 0; i < nvr && (in->held[vr[i]] == HELD || (in->held[vr[i]] == FEEDTHROUGH && in->feed_valid)); ++i) {
    }
    if (i < nvr) return 0;
    if (type == TYPE_REAL)
        for (i = 0; i < nvr; ++i) ((fmi2Real *)values)[i] = in->cache[vr[i]];
    else
        for (i = 0; i < nvr; ++i) ((fmi2Boolean *)values)[i] = in->cache[vr[i]] != 0.0 ? fmi2True : fmi2False;
    return 1;
}

static inline int fast_set(Instance *in, const fmi2ValueReference vr[], size_t nvr, const fmi2Real values[]) {
    /* an accepted tuple's values, all finite and in range, are buffered */
    int k = in->stepping == STEPPING ? find_tuple(in, vr, nvr) : -1;
    const InputTuple *t;
    size_t i;
    if (k < 0 || !in->tuples[k].names || (in->pending >= 0 && in->pending != k)) return 0;
    t = &in->tuples[k];
    for (i = 0; i < nvr; ++i)
        if (!(isfinite(values[i]) && t->low[i] <= values[i] && values[i] <= t->high[i])) return 0;
    memcpy(t->values, values, nvr * sizeof *values);
    in->pending = k;
    return 1;
}

/* After set_real accepted the tuple `refs` (= vr) while stepping: learn it.  GIL held; 0 on a Python error. */
int remember_tuple(Instance *in, const fmi2ValueReference vr[], size_t nvr, PyObject *refs);
/* doStep through binary_step (k begun with CALL_PLAIN); STEPPING after an accepted step. */
void fast_step(Call *k, fmi2Real t, fmi2Real h);

#endif /* FMI2_PYTHON_H */
