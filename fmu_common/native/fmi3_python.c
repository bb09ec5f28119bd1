/*
 * fmi3_python.c -- the project's FMI 3.0 co-simulation binary for its Python FMUs.
 *
 * One shared library, copied into every FMI 3.0 FMU as
 * binaries/x86_64-linux/<modelIdentifier>.so (tooling/native.py).  It is
 * this file, which includes fmi2_python.c: the FMI 2.0 implementation
 * (finding and starting a CPython 3.9+, the bootstrap, the calls into the
 * slave, its refusals, the FMU state and its serialized form) is the one
 * behind both versions, and each fmi3 function below is the FMI 3.0 face of
 * the fmi2 function that does the work.  A version script (tooling/native.py)
 * exports only the fmi3 functions from this binary: the fmi2 ones are
 * internal here.
 *
 * What FMI 3.0 changes at this boundary:
 *   - instantiation: fmi3InstantiateCoSimulation takes a resource path (not
 *     a URI) and a logger of its own; eventModeUsed and earlyReturnAllowed
 *     must be false (hasEventMode="false", no early return);
 *   - the logger: (instanceEnvironment, status, category, message); the
 *     message is plain text (no format: the '%' that FMI 2.0's escaping
 *     doubles are undoubled), and a message of the FMI 2.0 core that starts
 *     with an fmi2 function's name is given the name of the fmi3 function
 *     the host called;
 *   - fmi3EnterInitializationMode carries the experiment (fmi2SetupExperiment);
 *   - fmi3DoStep reports earlyReturn false, no event handling, the last
 *     successful time; fmi3Discard (the slave declined the step) comes with
 *     terminateSimulation false, as fmi2Discard does;
 *   - the value types: Float64 = fmi2Real, Int32 = fmi2Integer, fmi3Boolean
 *     is a C bool (converted), String = fmi2String; no variable is an array,
 *     so nValues must equal nValueReferences.
 *   - the independent variable "time" (FMI 3.0 requires one), whose value
 *     reference follows the slave's (tooling/model_description.py: the
 *     number of its variables), is read-only and answered here: the start
 *     time, then the last successful doStep's end; an FMU state keeps it
 *     (in memory beside the state, serialized after the core's bytes).
 *   - Model Exchange (a class with model_exchange, the HypersonicVehicle):
 *     fmi3InstantiateModelExchange and the fmi3 Model Exchange functions are
 *     the core's fmi2 ones (fmi3UpdateDiscreteStates = fmi2NewDiscreteStates,
 *     fmi3GetContinuousStateDerivatives = fmi2GetDerivatives, SetTime also
 *     sets "time"); the two counts are the slave's (_me_counts); on a
 *     co-simulation instance they are refused as below.
 * Status codes are the same numbers in both versions (OK 0 ... Fatal 4).
 * Every other fmi3 function exists and returns fmi3Error with one logged line.
 */
#include <stdio.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_python.c" /* the FMI 2.0 core: its entry points are internal in this binary */
#include "fmi3Functions.h"

#define MAX_TIMED_STATES 64 /* FMU states whose time an instance remembers */

/* An fmi3Instance is the FMI 2.0 core's instance (its known-pointer checks:
 * a foreign, freed or twice-freed pointer is refused, never read); this, its
 * FMI 3.0 data, is the core instance's `face`, freed with it. */
typedef struct {
    fmi2Component component;           /* the core instance; NULL only while instantiating */
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback logger;
    const char *function;              /* the fmi3 function being called, for the log */
    const char *core;                  /* the fmi2 function doing its work */
    fmi3Float64 time;                  /* the independent variable */
    fmi3FMUState states[MAX_TIMED_STATES]; /* live FMU states of this instance ... */
    fmi3Float64 state_times[MAX_TIMED_STATES]; /* ... and their times */
} Instance3;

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

/* The live instance `instance`, or NULL (an unknown pointer has no logger to say so). */
static Instance3 *instance3(fmi3Instance instance) {
    Instance *core = find_instance(instance);
    return core ? (Instance3 *)core->face : NULL;
}

static void log3(Instance3 *in, fmi3Status status, const char *category, const char *text) {
    if (in && in->logger) in->logger(in->environment, status, category, text);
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

/* The start of every entry point with an instance: the live Instance3 `in`
 * (else fmi3Error), the function's name and its fmi2 counterpart's for the log. */
#define ENTER(instance, name, fmi2name)         \
    Instance3 *in = instance3(instance);        \
    if (!in) return fmi3Error;                  \
    in->function = name;                        \
    in->core = fmi2name

static fmi3Status unsupported(fmi3Instance instance, const char *function) {
    Instance3 *in = instance3(instance);
    char line[256];
    if (!in) return fmi3Error;
    snprintf(line, sizeof line, "%s: not supported by this FMU (FMI 3.0 co-simulation without event mode, "
             "clocks, arrays of other types or derivatives: see its modelDescription)", function);
    log3(in, fmi3Error, "logStatusError", line);
    return fmi3Error;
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

/* ------------------------------------------------------------------ Model Exchange */
/* Each function is its fmi2 counterpart on an instance of fmuType
 * fmi2ModelExchange (the state machine, the counts and the messages are the
 * core's and Python's, fmu_common/model_exchange.py, with the fmi3 name);
 * on a co-simulation instance it is refused as every unsupported function. */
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

/* Item `which` (0: nx, 1: ni) of the slave's _me_counts() into *count. */
static fmi3Status get_count(Instance3 *in, size_t which, size_t *count) {
    Instance *core = find_instance(in->component);
    PyGILState_STATE gil;
    PyObject *fast;
    fmi2Status status;
    long value;
    if (!count) {
        char line[120];
        snprintf(line, sizeof line, "%s: the output argument is NULL", in->function);
        log3(in, fmi3Error, "logStatusError", line);
        return fmi3Error;
    }
    gil = enter_python();
    fast = call_for_sequence(core, "_me_counts", NULL, 0, 2, in->function, &status);
    if (fast) {
        value = p_PyLong_AsLong(PySequence_Fast_ITEMS(fast)[which]);
        if (value < 0) status = python_failed(core, in->function);
        else *count = (size_t)value;
        p_Py_DecRef(fast);
    }
    leave_python(gil);
    return (fmi3Status)status;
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

/* ------------------------------------------------------------------ the rest of FMI 3.0: refused */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
fmi3Status fmi3GetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float32 values[], size_t nValues) {
    return unsupported(instance, "fmi3GetFloat32");
}
fmi3Status fmi3GetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int8 values[], size_t nValues) {
    return unsupported(instance, "fmi3GetInt8");
}
fmi3Status fmi3GetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt8 values[], size_t nValues) {
    return unsupported(instance, "fmi3GetUInt8");
}
fmi3Status fmi3GetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int16 values[], size_t nValues) {
    return unsupported(instance, "fmi3GetInt16");
}
fmi3Status fmi3GetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt16 values[], size_t nValues) {
    return unsupported(instance, "fmi3GetUInt16");
}
fmi3Status fmi3GetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt32 values[], size_t nValues) {
    return unsupported(instance, "fmi3GetUInt32");
}
fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int64 values[], size_t nValues) {
    return unsupported(instance, "fmi3GetInt64");
}
fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 values[], size_t nValues) {
    return unsupported(instance, "fmi3GetUInt64");
}
fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    return unsupported(instance, "fmi3GetBinary");
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]) {
    return unsupported(instance, "fmi3GetClock");
}
fmi3Status fmi3SetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float32 values[], size_t nValues) {
    return unsupported(instance, "fmi3SetFloat32");
}
fmi3Status fmi3SetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int8 values[], size_t nValues) {
    return unsupported(instance, "fmi3SetInt8");
}
fmi3Status fmi3SetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt8 values[], size_t nValues) {
    return unsupported(instance, "fmi3SetUInt8");
}
fmi3Status fmi3SetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int16 values[], size_t nValues) {
    return unsupported(instance, "fmi3SetInt16");
}
fmi3Status fmi3SetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt16 values[], size_t nValues) {
    return unsupported(instance, "fmi3SetUInt16");
}
fmi3Status fmi3SetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt32 values[], size_t nValues) {
    return unsupported(instance, "fmi3SetUInt32");
}
fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int64 values[], size_t nValues) {
    return unsupported(instance, "fmi3SetInt64");
}
fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 values[], size_t nValues) {
    return unsupported(instance, "fmi3SetUInt64");
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    return unsupported(instance, "fmi3SetBinary");
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]) {
    return unsupported(instance, "fmi3SetClock");
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies) {
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    return unsupported(instance, "fmi3GetVariableDependencies");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    return unsupported(instance, "fmi3GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterConfigurationMode");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3ExitConfigurationMode");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    return unsupported(instance, "fmi3GetIntervalDecimal");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    return unsupported(instance, "fmi3GetIntervalFraction");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]) {
    return unsupported(instance, "fmi3GetShiftDecimal");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    return unsupported(instance, "fmi3GetShiftFraction");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 intervals[]) {
    return unsupported(instance, "fmi3SetIntervalDecimal");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    return unsupported(instance, "fmi3SetIntervalFraction");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 shifts[]) {
    return unsupported(instance, "fmi3SetShiftDecimal");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    return unsupported(instance, "fmi3SetShiftFraction");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return unsupported(instance, "fmi3EvaluateDiscreteStates");
}
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterStepMode");
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    return unsupported(instance, "fmi3GetOutputDerivatives");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime) {
    return unsupported(instance, "fmi3ActivateModelPartition");
}
#pragma GCC diagnostic pop
