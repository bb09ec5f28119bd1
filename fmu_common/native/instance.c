/*
 * instance.c -- the instances and FMU states this copy of the library made
 * (known pointers), logging, the slave's exceptions mapped to a status (the
 * one logger: Python raises, C logs), and the slave's creation and release.
 */
#include "fmi2_python.h"

#include <dlfcn.h>
#include <stdarg.h>

InstanceSlot first_instances[FIRST_SLOTS];
StateSlot first_states[FIRST_SLOTS];
Pool instance_pool = {INSTANCE_TAG, INSTANCE_STRIDE, {(char *)first_instances}, 1, 0, 0, NULL, NULL,
                      PTHREAD_MUTEX_INITIALIZER};
Pool state_pool = {STATE_TAG, STATE_STRIDE, {(char *)first_states}, 1, 0, 0, NULL, NULL,
                   PTHREAD_MUTEX_INITIALIZER};

/* ------------------------------------------------------------------ known pointers (fmi2_python.h) */
/* pool_find beyond the first chunk. */
Slot *pool_find_allocated(Pool *pool, const void *p, size_t stride, unsigned long tag) {
    int k, n = __atomic_load_n(&pool->n_chunks, __ATOMIC_ACQUIRE);
    for (k = 1; k < n; ++k) {
        uintptr_t offset = (uintptr_t)p - (uintptr_t)pool->chunks[k]; /* wraps (huge) below the chunk */
        if (offset < (FIRST_SLOTS * stride) << k) return live_slot(p, offset, stride, tag);
    }
    return NULL;
}


/* A zeroed slot that is not live yet (pool_publish makes it so), or NULL:
 * out of memory. */
Slot *pool_take(Pool *pool) {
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

void pool_publish(Pool *pool, Slot *slot) {
    __atomic_store_n(&slot->tag, pool->tag, __ATOMIC_RELEASE);
}

/* Make a live slot unknown; 0 if it was not live (freed already). */
int pool_retire(Pool *pool, Slot *slot) {
    int live;
    pthread_mutex_lock(&pool->lock);
    live = __atomic_load_n(&slot->tag, __ATOMIC_ACQUIRE) == pool->tag;
    if (live) __atomic_store_n(&slot->tag, 0UL, __ATOMIC_RELEASE);
    pthread_mutex_unlock(&pool->lock);
    return live;
}

/* Give back a slot that is not live (retired, or never published), once its
 * contents are released. */
void pool_give_back(Pool *pool, Slot *slot) {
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
void log_text(Instance *in, fmi2Status status, const char *category, const char *text) {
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

void log_message(Instance *in, fmi2Status status, const char *category, const char *fmt, ...) {
    char buffer[8192];
    va_list args;
    va_start(args, fmt);
    vsnprintf(buffer, sizeof buffer, fmt, args);
    va_end(args);
    log_text(in, status, category, buffer);
}


/* ------------------------------------------------------------------ the slave's messages and exceptions */
fmi2Status refused_after_fatal(Instance *in, const char *function) {
    log_message(in, fmi2Error, "logStatusError",
                "%s: refused after an earlier fmi2Fatal (only fmi2FreeInstance is allowed)", function);
    return fmi2Error;
}

int begin_call(Call *k, Instance *in, const char *function, CallKind kind) {
    k->in = in;
    k->function = function;
    k->status = fmi2OK;
    k->gil = enter_python();
    if (kind == CALL_CHANGES_STATE) stop_stepping(in);
    if ((kind & CALL_SEES_INPUTS) && !flush_inputs(in)) return failed(k);
    return 1;
}

void call_method(Call *k, const char *name, PyObject *const *args, size_t nargs) {
    PyObject *method = checked(k, p_PyObject_GetAttrString(k->in->slave, name));
    PyObject *result = method ? checked(k, call(method, args, nargs)) : NULL;
    if (method) p_Py_DecRef(method);
    if (result) p_Py_DecRef(result);
}

void drain_log(Instance *in) {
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
        if (utf8) log_text(in, (fmi2Status)level, cat, utf8);
        p_PyErr_Clear();
        if (status) p_Py_DecRef(status);
        if (category) p_Py_DecRef(category);
        if (msg) p_Py_DecRef(msg);
        if (text) p_Py_DecRef(text);
    }
    if (p_PyList_SetSlice(in->queue, 0, n, NULL) != 0) p_PyErr_Clear();
}

/* The Python call failed: map its exception to a status and log it once. */
fmi2Status python_failed(Instance *in, const char *function) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    fmi2Status status;
    int interrupted = 0;
    stop_stepping(in); /* the slave refused or failed: its state is its own again */
    in->pending = -1;
    p_PyErr_Fetch(&type, &value, &tb);
    p_PyErr_NormalizeException(&type, &value, &tb);
    drain_log(in);
    if (type && in->error_class && p_PyErr_GivenExceptionMatches(type, in->error_class)) {
        PyObject *text = value ? p_PyObject_Str(value) : NULL;
        const char *utf8 = text ? p_PyUnicode_AsUTF8(text) : NULL;
        p_PyErr_Clear();
        /* the refusal's one line: the slave raised it without logging it */
        log_text(in, fmi2Error, "logStatusError", utf8 ? utf8 : "error without a message");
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

/* ------------------------------------------------------------------ the slave */
void release_slave(Instance *in) {
    PyObject **refs[] = {&in->slave, &in->error_class, &in->queue, &in->strings, &in->m_do_step,
                         &in->m_get_real, &in->m_set_real, &in->m_get_integer, &in->m_set_integer,
                         &in->m_get_boolean, &in->m_set_boolean, &in->m_get_string, &in->m_set_string};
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
int create_slave(Instance *in) {
    PyObject *instantiate = bootstrap_function("instantiate");
    PyObject *args[6], *result;
    PyObject *types = NULL;
    int ok = 0, i;
    /* until the slave names its own: the bootstrap's refusals are fmi2Error too */
    in->error_class = bootstrap_function("RuntimeMismatch");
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
void free_instance_memory(Instance *in) {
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
void free_states_of(const Instance *in, int with_python) {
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
int logger_is_fmpy_proxy(fmi2CallbackLogger logger) {
    Dl_info info;
    union { fmi2CallbackLogger f; void *p; } u;
    u.f = logger;
    return logger && dladdr(u.p, &info) && info.dli_fname && strstr(info.dli_fname, "fmpy/logging");
}

/* file:///path, file:/path or file://localhost/path, %-escapes decoded. */
char *uri_to_path(const char *uri) {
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
char *resources_beside_library(void) {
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

