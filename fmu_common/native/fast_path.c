/*
 * fast_path.c -- the stepping fast path (docs/fmi-notes.md).
 *
 * A slave that is an FmuBase names its held outputs (binary_held_outputs) and
 * steps through one Python call, binary_step, which returns them.  Its
 * state, in->stepping (fmi2_python.h):
 *
 *     NOT_STEPPING --doStep through binary_step, held outputs returned--> STEPPING
 *     STEPPING --any Python call that may change the outputs or the state
 *                (begin_call with CALL_CHANGES_STATE), a refusal or an
 *                exception (python_failed), the next doStep--> NOT_STEPPING
 *
 * While STEPPING an fmi2GetReal of held outputs only is answered
 * from cache[], and an fmi2SetReal of an accepted tuple of inputs whose values
 * are all finite and inside the variables' [min, max] is buffered; the buffer
 * goes to Python with the next doStep (binary_step), or through set_real before
 * any other Python call (flush_inputs), so the slave sees every value in the
 * host's order.  Anything else (a value it would refuse, another variable,
 * another state) is a Python call exactly as without the fast path, so the
 * state machine and every message stay in Python.
 */
#include "fmi2_python.h"

/* ------------------------------------------------------------------ learning the slave's outputs and inputs */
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
void free_fast_path_memory(Instance *in) {
    int i;
    for (i = 0; i < in->n_tuples; ++i)
        free_input_tuple(&in->tuples[i]);
    free(in->held);
    free(in->cache);
    free(in->held_vrs);
    free(in->feed_vrs);
    in->held = NULL;
    in->cache = NULL;
    in->held_vrs = NULL;
    in->feed_vrs = NULL;
    in->n_held = in->n_feed = 0;
    stop_stepping(in);
}

/* Forget the fast path's Python objects and memory: GIL held. */
void release_fast_path(Instance *in) {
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

/* The value references slave.<name>() returns, (Real ones, Boolean ones),
 * marked `mark` in in->held and listed in a new array *vrs of *n.
 * `optional`: a slave without the method has none.  GIL held; 0 on an error
 * (logged or a Python exception set). */
static int learn_outputs(Instance *in, const char *name, int optional, unsigned char mark,
                         fmi2ValueReference **vrs, size_t *n) {
    PyObject *method = p_PyObject_GetAttrString(in->slave, name);
    PyObject *answer, *pair = NULL, *groups[2] = {NULL, NULL};
    Py_ssize_t i, total = 0;
    int ok = 0, g;
    if (!method) {
        if (!optional) return 0;
        p_PyErr_Clear();
        return 1;
    }
    answer = call(method, NULL, 0);
    p_Py_DecRef(method);
    pair = answer ? p_PySequence_Fast(answer, "the outputs must be (Real, Boolean) references") : NULL;
    if (answer) p_Py_DecRef(answer);
    if (!pair) return 0;
    if (PySequence_Fast_GET_SIZE(pair) != 2) {
        log_message(in, fmi2Error, "logStatusError", "fmi2Instantiate: %s() must return two sequences", name);
        goto done;
    }
    for (g = 0; g < 2; ++g) {
        groups[g] = p_PySequence_Fast(PySequence_Fast_ITEMS(pair)[g], "the outputs must be a sequence");
        if (!groups[g]) goto done;
        total += PySequence_Fast_GET_SIZE(groups[g]);
    }
    *vrs = malloc((size_t)(total ? total : 1) * sizeof **vrs);
    if (!*vrs) {
        log_text(in, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        goto done;
    }
    for (g = 0; g < 2; ++g) {
        for (i = 0; i < PySequence_Fast_GET_SIZE(groups[g]); ++i) {
            long vr = p_PyLong_AsLong(PySequence_Fast_ITEMS(groups[g])[i]);
            if (p_PyErr_Occurred()) goto done;
            if (vr < 0 || (size_t)vr >= in->n_vars || in->types[vr] != (g == 0 ? TYPE_REAL : TYPE_BOOLEAN)
                || in->held[vr]) {
                log_message(in, fmi2Error, "logStatusError",
                            "fmi2Instantiate: %s() names value reference %ld, not a %s variable "
                            "(or twice)", name, vr, g == 0 ? "Real" : "Boolean");
                goto done;
            }
            (*vrs)[(*n)++] = (fmi2ValueReference)vr;
            in->held[vr] = mark;
        }
    }
    ok = 1;
done:
    for (g = 0; g < 2; ++g)
        if (groups[g]) p_Py_DecRef(groups[g]);
    p_Py_DecRef(pair);
    return ok;
}

/* After the slave was created: its held outputs (slave.binary_held_outputs():
 * the value references of the Real ones, then of the Boolean ones) and its
 * feedthrough outputs (slave.binary_feedthrough_outputs(), the same shape;
 * optional).  A slave without binary_held_outputs (not an FmuBase) or with no
 * held output gets no fast path.  GIL held; 0 on an error (logged or a
 * Python exception set). */
int setup_fast_path(Instance *in) {
    PyObject *probe = p_PyObject_GetAttrString(in->slave, "binary_held_outputs");
    int ok = 0;
    in->pending = -1;
    if (!probe) { /* not an FmuBase: the FMI methods only */
        p_PyErr_Clear();
        return 1;
    }
    p_Py_DecRef(probe);
    in->held = calloc(in->n_vars ? in->n_vars : 1, 1);
    in->cache = calloc(in->n_vars ? in->n_vars : 1, sizeof *in->cache);
    if (!in->held || !in->cache) {
        log_text(in, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        goto done;
    }
    if (!learn_outputs(in, "binary_held_outputs", 0, HELD, &in->held_vrs, &in->n_held)) goto done;
    if (in->n_held == 0) { /* nothing held: the FMI methods only */
        release_fast_path(in);
        return 1;
    }
    if (!learn_outputs(in, "binary_feedthrough_outputs", 1, FEEDTHROUGH, &in->feed_vrs, &in->n_feed))
        goto done;
    in->m_fast_step = p_PyObject_GetAttrString(in->slave, "binary_step");
    in->m_fast_inputs = in->m_fast_step ? p_PyObject_GetAttrString(in->slave, "binary_inputs") : NULL;
    ok = in->m_fast_step && in->m_fast_inputs;
done:
    if (!ok) release_fast_path(in);
    return ok;
}

/* After set_real accepted the tuple `refs` (= vr) while stepping: ask the
 * slave once whether later calls may be buffered (binary_inputs: names and
 * bounds, or None).  When MAX_INPUT_TUPLES are known, the one remembered
 * longest ago is replaced (never the pending one: none is pending here).
 * GIL held; 0 on a Python error. */
int remember_tuple(Instance *in, const fmi2ValueReference vr[], size_t nvr, PyObject *refs) {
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
        fast = p_PySequence_Fast(answer, "binary_inputs() must return None or (names, minima, maxima)");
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
                     "fmi2SetReal: binary_inputs() returned no (names, minima, maxima); the values are set "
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
int flush_inputs(Instance *in) {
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

/* ------------------------------------------------------------------ stepping
 * (reads and writes while stepping: fast_get, fast_set in fmi2_python.h) */
/* The feedthrough outputs' values binary_step appended to the held ones: a
 * tuple of exactly n_feed (Real ones, then Boolean ones) kept in cache[]
 * (feed_valid) when each converts; anything else (the time the interpreted
 * step appends, a value that does not convert) leaves them to Python. */
static void take_feedthrough(Instance *in, PyObject *values) {
    PyObject *fast = p_PySequence_Fast(values, "feedthrough outputs");
    size_t i;
    int truth = 0;
    if (!fast) { /* not a sequence (the time): Python answers their reads */
        p_PyErr_Clear();
        return;
    }
    if ((size_t)PySequence_Fast_GET_SIZE(fast) == in->n_feed) {
        PyObject **items = PySequence_Fast_ITEMS(fast);
        for (i = 0; i < in->n_feed && truth >= 0; ++i) {
            fmi2ValueReference vr = in->feed_vrs[i];
            if (in->types[vr] == TYPE_REAL) {
                in->cache[vr] = p_PyFloat_AsDouble(items[i]);
            } else {
                truth = p_PyObject_IsTrue(items[i]);
                in->cache[vr] = truth > 0 ? 1.0 : 0.0;
            }
        }
        if (truth < 0 || p_PyErr_Occurred()) p_PyErr_Clear();
        else in->feed_valid = 1;
    }
    p_Py_DecRef(fast);
}

/* doStep through the fast path: one Python call, binary_step(t, h, names,
 * values), with the buffered inputs (or None, None); it returns the held
 * outputs (then the time, or the tuple of the feedthrough outputs), kept in
 * cache[], or None: declined (fmi2Discard). */
void fast_step(Call *k, fmi2Real t, fmi2Real h) {
    Instance *in = k->in;
    PyObject *args[4], *result = NULL, *fast = NULL, *values = NULL;
    InputTuple *pending = in->pending >= 0 ? &in->tuples[in->pending] : NULL;
    size_t i;
    stop_stepping(in);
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
    if (!checked(k, result)) return;
    if (result == py_none) { /* declined */
        p_Py_DecRef(result);
        k->status = fmi2Discard;
        return;
    }
    fast = checked(k, p_PySequence_Fast(result, "binary_step() must return the held outputs"));
    p_Py_DecRef(result);
    if (!fast) return;
    if ((size_t)PySequence_Fast_GET_SIZE(fast) < in->n_held) {
        log_message(in, fmi2Fatal, "logStatusFatal", "fmi2DoStep: the FMU returned %zd values for %zu held outputs",
                    PySequence_Fast_GET_SIZE(fast), in->n_held);
        in->fatal = 1;
        k->status = fmi2Fatal;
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
        if (truth < 0 || p_PyErr_Occurred()) failed(k);
        else {
            in->stepping = STEPPING;
            if (in->n_feed && (size_t)PySequence_Fast_GET_SIZE(fast) == in->n_held + 1)
                take_feedthrough(in, items[in->n_held]);
        }
    }
    p_Py_DecRef(fast);
}
