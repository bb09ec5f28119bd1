/*
 * fmi2_functions.c -- the FMI 2.0 co-simulation functions: instantiation and
 * the lifecycle, get and set, doStep and its status.  Each is one
 * CHECK_INSTANCE and one begin_call/end_call pair (fmi2_python.h) around
 * the slave's method; the state machine and every refusal's message are
 * Python's (fmu_common.base), logged here once.
 */
#include "fmi2_python.h"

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

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    PyObject *args[3];
    Call k;
    int i;
    CHECK_INSTANCE(c, "fmi2SetupExperiment")
    if (begin_call(&k, in, "fmi2SetupExperiment", CALL_CHANGES_STATE)) {
        args[0] = p_PyFloat_FromDouble(startTime);
        args[1] = stopTimeDefined ? p_PyFloat_FromDouble(stopTime) : (p_Py_IncRef(py_none), py_none);
        args[2] = toleranceDefined ? p_PyFloat_FromDouble(tolerance) : (p_Py_IncRef(py_none), py_none);
        if (args[0] && args[1] && args[2]) call_method(&k, "setup_experiment", args, 3);
        else failed(&k);
        for (i = 0; i < 3; ++i)
            if (args[i]) p_Py_DecRef(args[i]);
    }
    in->last_successful_time = startTime;
    return end_call(&k);
}

static fmi2Status call_no_args(fmi2Component c, const char *name, const char *function) {
    Call k;
    CHECK_INSTANCE(c, function)
    if (begin_call(&k, in, function, CALL_CHANGES_STATE)) call_method(&k, name, NULL, 0);
    return end_call(&k);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return call_no_args(c, "enter_initialization_mode", "fmi2EnterInitializationMode");
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return call_no_args(c, "exit_initialization_mode", "fmi2ExitInitializationMode");
}
fmi2Status fmi2Terminate(fmi2Component c) { return call_no_args(c, "terminate", "fmi2Terminate"); }

/* A new slave (create_slave logs why it failed: the instance is then fatal). */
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
/* ------------------------------------------------------------------ get and set */
int check_references(Instance *in, const fmi2ValueReference vr[], size_t nvr, VarType type,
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

PyObject *reference_tuple(const fmi2ValueReference vr[], size_t nvr) {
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
    PyObject *args[2] = {NULL, NULL}, *method, *result;
    Call k;
    size_t i;
    CHECK_INSTANCE(c, function)
    in->feed_valid = 0; /* the feedthrough outputs may change with any value set */
    if (!check_references(in, vr, nvr, type, function)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (!values) {
        log_message(in, fmi2Error, "logStatusError", "%s: value array is NULL", function);
        return fmi2Error;
    }
    if (type == TYPE_REAL && fast_set(in, vr, nvr, values)) return fmi2OK; /* buffered while stepping */
    method = type == TYPE_REAL ? in->m_set_real : type == TYPE_INTEGER ? in->m_set_integer
           : type == TYPE_BOOLEAN ? in->m_set_boolean : in->m_set_string;
    if (begin_call(&k, in, function, CALL_SEES_INPUTS)) {
        args[0] = reference_tuple(vr, nvr);
        args[1] = p_PyTuple_New((Py_ssize_t)nvr);
        for (i = 0; args[1] && i < nvr; ++i) {
            PyObject *v = convert(values, i);
            if (!v || p_PyTuple_SetItem(args[1], (Py_ssize_t)i, v) != 0) {
                p_Py_DecRef(args[1]);
                args[1] = NULL;
            }
        }
        result = args[0] && args[1] ? call(method, args, 2) : NULL;
        if (checked(&k, result)) p_Py_DecRef(result);
        /* accepted while stepping: may later calls be buffered? */
        if (k.status == fmi2OK && type == TYPE_REAL && in->stepping == STEPPING &&
            !remember_tuple(in, vr, nvr, args[0]))
            failed(&k);
        if (args[0]) p_Py_DecRef(args[0]);
        if (args[1]) p_Py_DecRef(args[1]);
    }
    return end_call(&k);
}

/* get_<type>(vrs) returns a sequence; each item goes to `store` (0: a Python error). */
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
    PyObject *refs, *result = NULL, *fast, *method;
    Call k;
    size_t i;
    CHECK_INSTANCE(c, function)
    if (!check_references(in, vr, nvr, type, function)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (!values) {
        log_message(in, fmi2Error, "logStatusError", "%s: value array is NULL", function);
        return fmi2Error;
    }
    if (fast_get(in, vr, nvr, values, type)) return fmi2OK; /* held outputs while stepping */
    method = type == TYPE_REAL ? in->m_get_real : type == TYPE_INTEGER ? in->m_get_integer
           : type == TYPE_BOOLEAN ? in->m_get_boolean : in->m_get_string;
    if (begin_call(&k, in, function, CALL_SEES_INPUTS)) {
        if (type == TYPE_STRING && p_PyList_SetSlice(in->strings, 0, p_PyList_Size(in->strings), NULL) != 0)
            p_PyErr_Clear();
        refs = reference_tuple(vr, nvr);
        if (refs) result = call(method, &refs, 1);
        fast = checked(&k, result ? p_PySequence_Fast(result, "get_* must return a sequence") : NULL);
        if (fast && (size_t)PySequence_Fast_GET_SIZE(fast) != nvr) {
            log_message(in, fmi2Fatal, "logStatusFatal", "%s: the FMU returned %zd values for %zu references",
                        function, PySequence_Fast_GET_SIZE(fast), nvr);
            in->fatal = 1;
            k.status = fmi2Fatal;
        } else if (fast) {
            PyObject **items = PySequence_Fast_ITEMS(fast);
            for (i = 0; i < nvr; ++i)
                if (!store(in, items[i], values, i)) break;
            if (i < nvr) failed(&k);
        }
        if (fast) p_Py_DecRef(fast);
        if (result) p_Py_DecRef(result);
        if (refs) p_Py_DecRef(refs);
    }
    return end_call(&k);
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
/* Through the fast path (fast_path.c) when the slave has one, else do_step
 * (False: declined, fmi2Discard). */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    PyObject *args[2], *result = NULL;
    fmi2Status status;
    Call k;
    CHECK_INSTANCE(c, "fmi2DoStep")
    (void)noSetFMUStatePriorToCurrentPoint;
    if (in->model_exchange) {
        log_text(in, fmi2Error, "logStatusError", "fmi2DoStep: this instance is Model Exchange (fmuType "
                 "fmi2ModelExchange): the host integrates it, there is no doStep");
        return fmi2Error;
    }
    begin_call(&k, in, "fmi2DoStep", CALL_PLAIN);
    if (in->m_fast_step) {
        fast_step(&k, currentCommunicationPoint, communicationStepSize);
    } else {
        args[0] = p_PyFloat_FromDouble(currentCommunicationPoint);
        args[1] = p_PyFloat_FromDouble(communicationStepSize);
        if (args[0] && args[1]) result = call(in->m_do_step, args, 2);
        if (checked(&k, result)) {
            int accepted = p_PyObject_IsTrue(result);
            p_Py_DecRef(result);
            if (accepted < 0) failed(&k);
            else if (!accepted) k.status = fmi2Discard;
        }
        if (args[0]) p_Py_DecRef(args[0]);
        if (args[1]) p_Py_DecRef(args[1]);
    }
    if (k.status == fmi2OK) in->last_successful_time = currentCommunicationPoint + communicationStepSize;
    status = end_call(&k);
    in->last_step_status = status;
    return status;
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
