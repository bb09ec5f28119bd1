/*
 * fmi3_python.c -- the FMI 3.0 co-simulation functions (fmi3_python.h): the
 * instance and its log, instantiation, the lifecycle, get and set, the FMU state.
 */
#include "fmi3_python.h"

/* The value reference of "time": the first after the slave's variables. */
static size_t time_reference(const Instance3 *in) {
    const Instance *core = find_instance(in->component);
    return core ? core->n_vars : (size_t)-1;
}

/* Remember `time` as the time of `state` (forget == 0), or forget the state (forget != 0);
 * beyond MAX_TIMED_STATES live states a new one's time is not kept. */
static void keep_state_time(Instance3 *in, fmi3FMUState state, fmi3Float64 time, int forget) {
    int i, free_slot = -1;
    for (i = 0; i < MAX_TIMED_STATES; ++i) {
        if (in->states[i] == state) {
            if (forget) in->states[i] = NULL;
            else in->state_times[i] = time;
            return;
        }
        if (!in->states[i] && free_slot < 0) free_slot = i;
    }
    if (!forget && free_slot >= 0) {
        in->states[free_slot] = state;
        in->state_times[free_slot] = time;
    }
}

/* 1 and the time kept with `state` in *time; 0 if none is kept (fmi3SetFMUState then leaves the time). */
static int state_time(const Instance3 *in, fmi3FMUState state, fmi3Float64 *time) {
    int i;
    for (i = 0; i < MAX_TIMED_STATES; ++i)
        if (in->states[i] == state && state) {
            *time = in->state_times[i];
            return 1;
        }
    return 0;
}


/* The FMI 2.0 core's logger: undo its '%' escaping, write the name of the
 * fmi3 function the host called in place of the fmi2 function doing the work
 * (the core's messages, and the slave's, name it), hand over to the FMI 3.0
 * logger. */
static void forward_log(fmi2ComponentEnvironment environment, fmi2String instanceName, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Instance3 *in = (Instance3 *)environment;
    const char *text = message ? message : "", *p;
    size_t core = in && in->core ? strlen(in->core) : 0, count = 0, i, j;
    char *plain;
    (void)instanceName;
    if (!in || !in->logger) return;
    for (p = core ? strstr(text, in->core) : NULL; p; p = strstr(p + core, in->core)) ++count;
    plain = malloc(strlen(text) + count * (count ? strlen(in->function) : 0) + 1);
    if (!plain) return;
    for (i = 0, j = 0; text[i];) {
        if (count && strncmp(text + i, in->core, core) == 0) {
            strcpy(plain + j, in->function);
            j += strlen(in->function);
            i += core;
            continue;
        }
        plain[j++] = text[i];
        i += text[i] == '%' && text[i + 1] == '%' ? 2 : 1;
    }
    plain[j] = '\0';
    in->logger(in->environment, (fmi3Status)status, category ? category : "logAll", plain);
    free(plain);
}

/* file:// URI of a resource path (FMI 3.0 passes a path; the FMI 2.0 core takes a URI). */
static char *path_to_uri(const char *path) {
    size_t n = 0, i, j;
    char *uri;
    for (i = 0; path[i]; ++i) n += path[i] == '%' ? 3 : 1;
    uri = malloc(n + sizeof "file://");
    if (!uri) return NULL;
    strcpy(uri, "file://");
    for (i = 0, j = strlen(uri); path[i]; ++i) {
        if (path[i] == '%') {
            memcpy(uri + j, "%25", 3);
            j += 3;
        } else {
            uri[j++] = path[i];
        }
    }
    uri[j] = '\0';
    return uri;
}

/* ------------------------------------------------------------------ the implemented functions */
const char *fmi3GetVersion(void) { return fmi3Version; }

/* The core instance of `type` behind the FMI 3.0 instance `in` (consumed:
 * freed when the core refuses), or NULL. */
static fmi3Instance instantiate_core(Instance3 *in, fmi2Type type, fmi3String instanceName,
                                     fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
                                     fmi3Boolean loggingOn) {
    fmi2CallbackFunctions callbacks;
    char *uri = NULL;
    if (resourcePath && *resourcePath) {
        uri = path_to_uri(resourcePath);
        if (!uri) {
            free(in);
            return NULL;
        }
    }
    memset(&callbacks, 0, sizeof callbacks);
    callbacks.logger = forward_log;
    callbacks.allocateMemory = calloc;
    callbacks.freeMemory = free;
    callbacks.componentEnvironment = in;
    in->component = fmi2Instantiate(instanceName, type, instantiationToken, uri, &callbacks,
                                    visible ? fmi2True : fmi2False, loggingOn ? fmi2True : fmi2False);
    free(uri);
    if (!in->component) {
        free(in);
        return NULL;
    }
    ((Instance *)in->component)->face = in; /* the host has not seen the pointer yet */
    return in->component;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance3 *in;
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->environment = instanceEnvironment;
    in->logger = logMessage;
    in->function = "fmi3InstantiateCoSimulation";
    in->core = "fmi2Instantiate";
    if (eventModeUsed || earlyReturnAllowed || nRequiredIntermediateVariables > 0) {
        log3(in, fmi3Error, "logStatusError",
             eventModeUsed ? "fmi3InstantiateCoSimulation: eventModeUsed refused (hasEventMode=\"false\")"
             : earlyReturnAllowed ? "fmi3InstantiateCoSimulation: earlyReturnAllowed refused (this FMU never "
                                    "returns early from fmi3DoStep)"
                                  : "fmi3InstantiateCoSimulation: requiredIntermediateVariables refused "
                                    "(providesIntermediateUpdate=\"false\")");
        free(in);
        return NULL;
    }
    return instantiate_core(in, fmi2CoSimulation, instanceName, instantiationToken, resourcePath, visible,
                            loggingOn);
}

/* Model Exchange (the HypersonicVehicle: a ModelExchange element in its
 * modelDescription): the core instance of fmuType fmi2ModelExchange; for a
 * class that is not a Model Exchange FMU the core refuses it, in one line. */
fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    Instance3 *in;
    in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->environment = instanceEnvironment;
    in->logger = logMessage;
    in->function = "fmi3InstantiateModelExchange";
    in->core = "fmi2Instantiate";
    return instantiate_core(in, fmi2ModelExchange, instanceName, instantiationToken, resourcePath, visible,
                            loggingOn);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: this FMI 3.0 FMU supports co-simulation only");
    return NULL;
}

/* The core frees the instance and its FMI 3.0 data once, whatever the threads;
 * an unknown or freed pointer is ignored. */
void fmi3FreeInstance(fmi3Instance instance) { fmi2FreeInstance(instance); }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ENTER(instance, "fmi3SetDebugLogging", "fmi2SetDebugLogging");
    return (fmi3Status)fmi2SetDebugLogging(in->component, loggingOn ? fmi2True : fmi2False, nCategories,
                                           categories);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    fmi2Status status;
    ENTER(instance, "fmi3EnterInitializationMode", "fmi2SetupExperiment");
    status = fmi2SetupExperiment(in->component, toleranceDefined ? fmi2True : fmi2False, tolerance, startTime,
                                 stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (status > fmi2Warning) return (fmi3Status)status;
    in->core = "fmi2EnterInitializationMode";
    in->time = startTime;
    return (fmi3Status)fmi2EnterInitializationMode(in->component);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER(instance, "fmi3ExitInitializationMode", "fmi2ExitInitializationMode");
    return (fmi3Status)fmi2ExitInitializationMode(in->component);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER(instance, "fmi3Terminate", "fmi2Terminate");
    return (fmi3Status)fmi2Terminate(in->component);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER(instance, "fmi3Reset", "fmi2Reset");
    in->time = 0.0;
    return (fmi3Status)fmi2Reset(in->component);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    fmi2Status status;
    fmi2Real last = currentCommunicationPoint;
    ENTER(instance, "fmi3DoStep", "fmi2DoStep");
    status = fmi2DoStep(in->component, currentCommunicationPoint, communicationStepSize,
                        noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    if (status <= fmi2Discard && fmi2GetRealStatus(in->component, fmi2LastSuccessfulTime, &last) != fmi2OK)
        last = currentCommunicationPoint;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = last;
    if (status <= fmi2Discard) in->time = last;
    return (fmi3Status)status;
}

/* ------------------------------------------------------------------ get and set */
/* No variable is an array: one value per value reference. */
#define CHECK_COUNT(function)                                                                      \
    if (nValues != nValueReferences) {                                                             \
        char line[200];                                                                            \
        snprintf(line, sizeof line, "%s: nValues %zu differs from nValueReferences %zu (no variable " \
                 "of this FMU is an array)", function, nValues, nValueReferences);                 \
        log3(in, fmi3Error, "logStatusError", line);                                               \
        return fmi3Error;                                                                          \
    }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    size_t i, n = 0, time_vr;
    fmi2ValueReference *rest;
    fmi2Real *got;
    fmi2Status status;
    ENTER(instance, "fmi3GetFloat64", "fmi2GetReal");
    CHECK_COUNT("fmi3GetFloat64")
    time_vr = time_reference(in);
    for (i = 0; i < nValueReferences; ++i) n += valueReferences[i] == time_vr;
    if (n == 0) return (fmi3Status)fmi2GetReal(in->component, valueReferences, nValueReferences, values);
    /* the time among them: the others from the core */
    rest = malloc((nValueReferences - n + 1) * sizeof *rest);
    got = malloc((nValueReferences - n + 1) * sizeof *got);
    if (!rest || !got) {
        free(rest);
        free(got);
        return fmi3Error;
    }
    for (i = 0, n = 0; i < nValueReferences; ++i)
        if (valueReferences[i] != time_vr) rest[n++] = valueReferences[i];
    status = n ? fmi2GetReal(in->component, rest, n, got) : fmi2OK;
    if (status <= fmi2Warning)
        for (i = 0, n = 0; i < nValueReferences; ++i)
            values[i] = valueReferences[i] == time_vr ? in->time : got[n++];
    free(rest);
    free(got);
    return (fmi3Status)status;
}
fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    size_t i, time_vr;
    ENTER(instance, "fmi3SetFloat64", "fmi2SetReal");
    CHECK_COUNT("fmi3SetFloat64")
    time_vr = time_reference(in);
    for (i = 0; i < nValueReferences; ++i)
        if (valueReferences[i] == time_vr) {
            log3(in, fmi3Error, "logStatusError", "fmi3SetFloat64: 'time' is the independent variable: "
                 "the host's time, not set (it follows fmi3EnterInitializationMode and fmi3DoStep)");
            return fmi3Error;
        }
    return (fmi3Status)fmi2SetReal(in->component, valueReferences, nValueReferences, values);
}

typedef char int32_is_fmi2Integer[sizeof(fmi3Int32) == sizeof(fmi2Integer) ? 1 : -1];

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    ENTER(instance, "fmi3GetInt32", "fmi2GetInteger");
    CHECK_COUNT("fmi3GetInt32")
    return (fmi3Status)fmi2GetInteger(in->component, valueReferences, nValueReferences, (fmi2Integer *)values);
}
fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    ENTER(instance, "fmi3SetInt32", "fmi2SetInteger");
    CHECK_COUNT("fmi3SetInt32")
    return (fmi3Status)fmi2SetInteger(in->component, valueReferences, nValueReferences,
                                      (const fmi2Integer *)values);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    fmi2Boolean *flags;
    fmi2Status status;
    size_t i;
    ENTER(instance, "fmi3GetBoolean", "fmi2GetBoolean");
    CHECK_COUNT("fmi3GetBoolean")
    flags = calloc(nValueReferences ? nValueReferences : 1, sizeof *flags);
    if (!flags) return fmi3Error;
    status = fmi2GetBoolean(in->component, valueReferences, nValueReferences, flags);
    if (status <= fmi2Warning)
        for (i = 0; i < nValueReferences; ++i) values[i] = flags[i] != fmi2False;
    free(flags);
    return (fmi3Status)status;
}
fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    fmi2Boolean *flags;
    fmi2Status status;
    size_t i;
    ENTER(instance, "fmi3SetBoolean", "fmi2SetBoolean");
    CHECK_COUNT("fmi3SetBoolean")
    flags = calloc(nValueReferences ? nValueReferences : 1, sizeof *flags);
    if (!flags) return fmi3Error;
    for (i = 0; i < nValueReferences; ++i) flags[i] = values[i] ? fmi2True : fmi2False;
    status = fmi2SetBoolean(in->component, valueReferences, nValueReferences, flags);
    free(flags);
    return (fmi3Status)status;
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues) {
    ENTER(instance, "fmi3GetString", "fmi2GetString");
    CHECK_COUNT("fmi3GetString")
    return (fmi3Status)fmi2GetString(in->component, valueReferences, nValueReferences, values);
}
fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3String values[], size_t nValues) {
    ENTER(instance, "fmi3SetString", "fmi2SetString");
    CHECK_COUNT("fmi3SetString")
    return (fmi3Status)fmi2SetString(in->component, valueReferences, nValueReferences, values);
}

/* ------------------------------------------------------------------ FMU state */
/* An fmi3FMUState is the FMI 2.0 core's fmi2FMUstate (the same checks, the
 * same serialized form). */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    fmi2Status status;
    ENTER(instance, "fmi3GetFMUState", "fmi2GetFMUstate");
    status = fmi2GetFMUstate(in->component, FMUState);
    if (status <= fmi2Warning) keep_state_time(in, *FMUState, in->time, 0);
    return (fmi3Status)status;
}
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    fmi2Status status;
    fmi3Float64 time;
    ENTER(instance, "fmi3SetFMUState", "fmi2SetFMUstate");
    status = fmi2SetFMUstate(in->component, FMUState);
    if (status <= fmi2Warning && state_time(in, FMUState, &time)) in->time = time;
    return (fmi3Status)status;
}
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    fmi3FMUState state = FMUState ? *FMUState : NULL;
    fmi2Status status;
    ENTER(instance, "fmi3FreeFMUState", "fmi2FreeFMUstate");
    status = fmi2FreeFMUstate(in->component, FMUState);
    if (status <= fmi2Warning && state) keep_state_time(in, state, 0.0, 1);
    return (fmi3Status)status;
}
/* The serialized form: the core's bytes, then the state's time (8 bytes, the host's byte order). */
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    fmi2Status status;
    ENTER(instance, "fmi3SerializedFMUStateSize", "fmi2SerializedFMUstateSize");
    status = fmi2SerializedFMUstateSize(in->component, FMUState, size);
    if (status <= fmi2Warning && size) *size += sizeof(fmi3Float64);
    return (fmi3Status)status;
}
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    fmi2Status status;
    fmi3Float64 time;
    ENTER(instance, "fmi3SerializeFMUState", "fmi2SerializeFMUstate");
    if (!serializedState || size < sizeof time) {
        log3(in, fmi3Error, "logStatusError", "fmi3SerializeFMUState: the buffer is smaller than "
             "fmi3SerializedFMUStateSize");
        return fmi3Error;
    }
    if (!state_time(in, FMUState, &time)) time = in->time;
    status = fmi2SerializeFMUstate(in->component, FMUState, (fmi2Byte *)serializedState, size - sizeof time);
    if (status <= fmi2Warning) memcpy(serializedState + size - sizeof time, &time, sizeof time);
    return (fmi3Status)status;
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    fmi2Status status;
    fmi3Float64 time;
    ENTER(instance, "fmi3DeserializeFMUState", "fmi2DeSerializeFMUstate");
    if (!serializedState || size < sizeof time) {
        log3(in, fmi3Error, "logStatusError", "fmi3DeserializeFMUState: too few bytes for an FMU state "
             "of this FMU");
        return fmi3Error;
    }
    memcpy(&time, serializedState + size - sizeof time, sizeof time);
    status = fmi2DeSerializeFMUstate(in->component, (const fmi2Byte *)serializedState, size - sizeof time,
                                     FMUState);
    if (status <= fmi2Warning) keep_state_time(in, *FMUState, time, 0);
    return (fmi3Status)status;
}
