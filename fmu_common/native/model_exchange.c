/*
 * model_exchange.c -- the FMI 2.0 Model Exchange functions.
 *
 * An instance of fmuType fmi2ModelExchange (FMI 2.0 chapter 3; the class is a
 * fmu_common.model_exchange.ModelExchangeFmu, which the bootstrap checked).
 * Each function is one call of the slave's binary_me_* method (and
 * fmi2Instantiate's of binary_begin_model_exchange, through the bootstrap):
 * public names, because they are a contract between this C and
 * fmu_common/model_exchange.py, renamed only in both at once.  The state
 * checks, the count checks (nx, ni) and every message are Python's; here
 * only the arguments and results cross.  On an instance of fmuType fmi2CoSimulation
 * they are refused in one line.
 */
#include "fmi2_python.h"

#define CHECK_MODEL_EXCHANGE(in, function)                                                     \
    if (!(in)->model_exchange) {                                                               \
        log_message(in, fmi2Error, "logStatusError", "%s: this instance is co-simulation (fmuType " \
                    "fmi2CoSimulation); Model Exchange functions need fmi2ModelExchange", function); \
        return fmi2Error;                                                                      \
    }

PyObject *call_for_sequence(Call *k, const char *name, PyObject *const *args, size_t nargs, size_t n) {
    Instance *in = k->in;
    PyObject *method, *result, *fast;
    method = checked(k, p_PyObject_GetAttrString(in->slave, name));
    result = method ? checked(k, call(method, args, nargs)) : NULL;
    if (method) p_Py_DecRef(method);
    fast = result ? checked(k, p_PySequence_Fast(result, "the FMU must return a sequence")) : NULL;
    if (result) p_Py_DecRef(result);
    if (fast && (size_t)PySequence_Fast_GET_SIZE(fast) != n) {
        log_message(in, fmi2Fatal, "logStatusFatal", "%s: the FMU returned %zd values for %zu", k->function,
                    PySequence_Fast_GET_SIZE(fast), n);
        in->fatal = 1;
        k->status = fmi2Fatal;
        p_Py_DecRef(fast);
        return NULL;
    }
    return fast;
}

/* The n floats the slave's method `name` returns, into out[]. */
static void call_for_reals(Call *k, const char *name, PyObject *const *args, size_t nargs, fmi2Real out[],
                           size_t n) {
    PyObject *fast = call_for_sequence(k, name, args, nargs, n);
    size_t i;
    if (!fast) return;
    for (i = 0; i < n; ++i) out[i] = p_PyFloat_AsDouble(PySequence_Fast_ITEMS(fast)[i]);
    p_Py_DecRef(fast);
    if (p_PyErr_Occurred()) failed(k);
}

/* fmi2Get{ContinuousStates,Derivatives,NominalsOfContinuousStates,EventIndicators}:
 * method(n) returns n floats (Python refuses a wrong n). */
static fmi2Status get_vector(fmi2Component c, const char *name, fmi2Real out[], size_t n, const char *function) {
    PyObject *count;
    Call k;
    CHECK_INSTANCE(c, function)
    CHECK_MODEL_EXCHANGE(in, function)
    if (n > 0 && !out) {
        log_message(in, fmi2Error, "logStatusError", "%s: value array is NULL", function);
        return fmi2Error;
    }
    if (begin_call(&k, in, function, CALL_CHANGES_STATE)) {
        count = checked(&k, p_PyLong_FromUnsignedLong((unsigned long)n));
        if (count) {
            call_for_reals(&k, name, &count, 1, out, n);
            p_Py_DecRef(count);
        }
    }
    return end_call(&k);
}

PyObject *real_tuple(const fmi2Real values[], size_t n) {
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

/* The slave's method `name`, without arguments. */
static fmi2Status call_model_exchange(fmi2Component c, const char *name, const char *function) {
    Call k;
    CHECK_INSTANCE(c, function)
    CHECK_MODEL_EXCHANGE(in, function)
    if (begin_call(&k, in, function, CALL_CHANGES_STATE)) call_method(&k, name, NULL, 0);
    return end_call(&k);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    PyObject *t;
    Call k;
    CHECK_INSTANCE(c, "fmi2SetTime")
    CHECK_MODEL_EXCHANGE(in, "fmi2SetTime")
    if (begin_call(&k, in, "fmi2SetTime", CALL_CHANGES_STATE)) {
        t = checked(&k, p_PyFloat_FromDouble(time));
        if (t) {
            call_method(&k, "binary_me_set_time", &t, 1);
            p_Py_DecRef(t);
        }
    }
    return end_call(&k);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    PyObject *values;
    Call k;
    CHECK_INSTANCE(c, "fmi2SetContinuousStates")
    CHECK_MODEL_EXCHANGE(in, "fmi2SetContinuousStates")
    if (nx > 0 && !x) {
        log_text(in, fmi2Error, "logStatusError", "fmi2SetContinuousStates: value array is NULL");
        return fmi2Error;
    }
    if (begin_call(&k, in, "fmi2SetContinuousStates", CALL_CHANGES_STATE)) {
        values = checked(&k, real_tuple(x, nx));
        if (values) {
            call_method(&k, "binary_me_set_continuous_states", &values, 1);
            p_Py_DecRef(values);
        }
    }
    return end_call(&k);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return get_vector(c, "binary_me_get_continuous_states", x, nx, "fmi2GetContinuousStates");
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    return get_vector(c, "binary_me_get_derivatives", derivatives, nx, "fmi2GetDerivatives");
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    return get_vector(c, "binary_me_get_nominals", x_nominal, nx, "fmi2GetNominalsOfContinuousStates");
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    return get_vector(c, "binary_me_get_event_indicators", eventIndicators, ni, "fmi2GetEventIndicators");
}
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return call_model_exchange(c, "binary_me_enter_event_mode", "fmi2EnterEventMode");
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return call_model_exchange(c, "binary_me_enter_continuous_time_mode", "fmi2EnterContinuousTimeMode");
}

/* The truth of item i of `fast` into *flag; 0 on a Python error. */
static int flag_at(PyObject *fast, Py_ssize_t i, fmi2Boolean *flag) {
    int truth = p_PyObject_IsTrue(PySequence_Fast_ITEMS(fast)[i]);
    *flag = truth > 0 ? fmi2True : fmi2False;
    return truth >= 0;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    PyObject *fast;
    Call k;
    CHECK_INSTANCE(c, "fmi2NewDiscreteStates")
    CHECK_MODEL_EXCHANGE(in, "fmi2NewDiscreteStates")
    if (!info) {
        log_text(in, fmi2Error, "logStatusError", "fmi2NewDiscreteStates: fmi2EventInfo is NULL");
        return fmi2Error;
    }
    if (begin_call(&k, in, "fmi2NewDiscreteStates", CALL_CHANGES_STATE)) {
        /* (newDiscreteStatesNeeded, terminateSimulation, nominalsOfContinuousStatesChanged,
         *  valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime) */
        fast = call_for_sequence(&k, "binary_me_new_discrete_states", NULL, 0, 6);
        if (fast) {
            if (!flag_at(fast, 0, &info->newDiscreteStatesNeeded) || !flag_at(fast, 1, &info->terminateSimulation) ||
                !flag_at(fast, 2, &info->nominalsOfContinuousStatesChanged) ||
                !flag_at(fast, 3, &info->valuesOfContinuousStatesChanged) ||
                !flag_at(fast, 4, &info->nextEventTimeDefined))
                failed(&k);
            else if ((info->nextEventTime = p_PyFloat_AsDouble(PySequence_Fast_ITEMS(fast)[5])) == -1.0 &&
                     p_PyErr_Occurred())
                failed(&k);
            p_Py_DecRef(fast);
        }
    }
    return end_call(&k);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    PyObject *fast, *arg;
    Call k;
    CHECK_INSTANCE(c, "fmi2CompletedIntegratorStep")
    CHECK_MODEL_EXCHANGE(in, "fmi2CompletedIntegratorStep")
    if (!enterEventMode || !terminateSimulation) {
        log_text(in, fmi2Error, "logStatusError", "fmi2CompletedIntegratorStep: an output argument is NULL");
        return fmi2Error;
    }
    if (begin_call(&k, in, "fmi2CompletedIntegratorStep", CALL_CHANGES_STATE)) {
        arg = checked(&k, p_PyBool_FromLong(noSetFMUStatePriorToCurrentPoint != fmi2False));
        fast = arg ? call_for_sequence(&k, "binary_me_completed_integrator_step", &arg, 1, 2) : NULL;
        if (fast) {
            if (!flag_at(fast, 0, enterEventMode) || !flag_at(fast, 1, terminateSimulation)) failed(&k);
            p_Py_DecRef(fast);
        }
        if (arg) p_Py_DecRef(arg);
    }
    return end_call(&k);
}

/* Model Exchange instances: the slave's exact Jacobian (binary_me_directional_derivative:
 * which unknowns and knowns it has, and the messages, are Python's).  A
 * co-simulation instance does not provide it (its CoSimulation element says
 * providesDirectionalDerivative="false"). */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    PyObject *args[3];
    Call k;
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
    if (begin_call(&k, in, "fmi2GetDirectionalDerivative", CALL_CHANGES_STATE)) {
        args[0] = reference_tuple(vUnknown_ref, nUnknown);
        args[1] = reference_tuple(vKnown_ref, nKnown);
        args[2] = real_tuple(dvKnown, nKnown);
        if (args[0] && args[1] && args[2])
            call_for_reals(&k, "binary_me_directional_derivative", args, 3, dvUnknown, nUnknown);
        else failed(&k);
        for (i = 0; i < 3; ++i)
            if (args[i]) p_Py_DecRef(args[i]);
    }
    return end_call(&k);
}
