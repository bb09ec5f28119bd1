/*
 * fmi3_model_exchange.c -- the FMI 3.0 Model Exchange functions (fmi3_python.h).
 *
 * Each function is its fmi2 counterpart on an instance of fmuType
 * fmi2ModelExchange (the state machine, the counts and the messages are the
 * core's and Python's, fmu_common/model_exchange.py, with the fmi3 name);
 * on a co-simulation instance it is refused as every unsupported function.
 */
#include "fmi3_python.h"

#define ENTER_ME(instance, name, fmi2name)                                   \
    ENTER(instance, name, fmi2name);                                         \
    if (!find_instance(in->component)->model_exchange) return unsupported(instance, name)

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ENTER_ME(instance, "fmi3EnterEventMode", "fmi2EnterEventMode");
    return (fmi3Status)fmi2EnterEventMode(in->component);
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ENTER_ME(instance, "fmi3EnterContinuousTimeMode", "fmi2EnterContinuousTimeMode");
    return (fmi3Status)fmi2EnterContinuousTimeMode(in->component);
}

/* No discrete states, no time events: every flag false (the core's answer). */
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    fmi2EventInfo info;
    fmi2Status status;
    ENTER_ME(instance, "fmi3UpdateDiscreteStates", "fmi2NewDiscreteStates");
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged ||
        !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime) {
        log3(in, fmi3Error, "logStatusError", "fmi3UpdateDiscreteStates: an output argument is NULL");
        return fmi3Error;
    }
    memset(&info, 0, sizeof info);
    status = fmi2NewDiscreteStates(in->component, &info);
    if (status > fmi2Warning) return (fmi3Status)status;
    *discreteStatesNeedUpdate = info.newDiscreteStatesNeeded != fmi2False;
    *terminateSimulation = info.terminateSimulation != fmi2False;
    *nominalsOfContinuousStatesChanged = info.nominalsOfContinuousStatesChanged != fmi2False;
    *valuesOfContinuousStatesChanged = info.valuesOfContinuousStatesChanged != fmi2False;
    *nextEventTimeDefined = info.nextEventTimeDefined != fmi2False;
    *nextEventTime = info.nextEventTime;
    return (fmi3Status)status;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    fmi2Boolean event = fmi2False, terminate = fmi2False;
    fmi2Status status;
    ENTER_ME(instance, "fmi3CompletedIntegratorStep", "fmi2CompletedIntegratorStep");
    status = fmi2CompletedIntegratorStep(in->component, noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False,
                                         enterEventMode ? &event : NULL, terminateSimulation ? &terminate : NULL);
    if (status > fmi2Warning) return (fmi3Status)status;
    *enterEventMode = event != fmi2False;
    *terminateSimulation = terminate != fmi2False;
    return (fmi3Status)status;
}

/* The time is also the independent variable "time" (fmi3GetFloat64). */
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    fmi2Status status;
    ENTER_ME(instance, "fmi3SetTime", "fmi2SetTime");
    status = fmi2SetTime(in->component, time);
    if (status <= fmi2Warning) in->time = time;
    return (fmi3Status)status;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    ENTER_ME(instance, "fmi3SetContinuousStates", "fmi2SetContinuousStates");
    return (fmi3Status)fmi2SetContinuousStates(in->component, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    ENTER_ME(instance, "fmi3GetContinuousStates", "fmi2GetContinuousStates");
    return (fmi3Status)fmi2GetContinuousStates(in->component, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    ENTER_ME(instance, "fmi3GetContinuousStateDerivatives", "fmi2GetDerivatives");
    return (fmi3Status)fmi2GetDerivatives(in->component, derivatives, nContinuousStates);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    ENTER_ME(instance, "fmi3GetNominalsOfContinuousStates", "fmi2GetNominalsOfContinuousStates");
    return (fmi3Status)fmi2GetNominalsOfContinuousStates(in->component, nominals, nContinuousStates);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    ENTER_ME(instance, "fmi3GetEventIndicators", "fmi2GetEventIndicators");
    return (fmi3Status)fmi2GetEventIndicators(in->component, eventIndicators, nEventIndicators);
}

/* Item `which` (0: nx, 1: ni) of the slave's binary_me_counts() into *count. */
static fmi3Status get_count(Instance3 *in, size_t which, size_t *count) {
    Instance *core = find_instance(in->component);
    PyObject *fast;
    long value;
    Call k;
    if (!count) {
        char line[120];
        snprintf(line, sizeof line, "%s: the output argument is NULL", in->function);
        log3(in, fmi3Error, "logStatusError", line);
        return fmi3Error;
    }
    if (begin_call(&k, core, in->function, CALL_CHANGES_STATE)) {
        fast = call_for_sequence(&k, "binary_me_counts", NULL, 0, 2);
        if (fast) {
            value = p_PyLong_AsLong(PySequence_Fast_ITEMS(fast)[which]);
            if (value < 0) failed(&k);
            else *count = (size_t)value;
            p_Py_DecRef(fast);
        }
    }
    return (fmi3Status)end_call(&k);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    ENTER_ME(instance, "fmi3GetNumberOfContinuousStates", "fmi3GetNumberOfContinuousStates");
    return get_count(in, 0, nContinuousStates);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    ENTER_ME(instance, "fmi3GetNumberOfEventIndicators", "fmi3GetNumberOfEventIndicators");
    return get_count(in, 1, nEventIndicators);
}

/* The exact Jacobian's product with the seed (the core's fmi2GetDirectionalDerivative):
 * no variable is an array, so nSeed equals nKnowns and nSensitivity nUnknowns. */
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    ENTER_ME(instance, "fmi3GetDirectionalDerivative", "fmi2GetDirectionalDerivative");
    if (nSeed != nKnowns || nSensitivity != nUnknowns) {
        char line[240];
        snprintf(line, sizeof line, "fmi3GetDirectionalDerivative: nSeed %zu / nSensitivity %zu differ from "
                 "nKnowns %zu / nUnknowns %zu (no variable of this FMU is an array)", nSeed, nSensitivity,
                 nKnowns, nUnknowns);
        log3(in, fmi3Error, "logStatusError", line);
        return fmi3Error;
    }
    return (fmi3Status)fmi2GetDirectionalDerivative(in->component, unknowns, nUnknowns, knowns, nKnowns, seed,
                                                    sensitivity);
}
