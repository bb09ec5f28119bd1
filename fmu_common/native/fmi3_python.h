/*
 * fmi3_python.h -- the project's FMI 3.0 co-simulation binary for its Python FMUs.
 *
 * One shared library, copied into every FMI 3.0 FMU as
 * binaries/x86_64-linux/<modelIdentifier>.so (tooling/native.py).  It is
 * these files (fmi3_python.c, fmi3_model_exchange.c, fmi3_unsupported.c)
 * compiled with the FMI 2.0 binary's (fmi2_python.h): the FMI 2.0
 * implementation (finding and starting a CPython 3.9+, the bootstrap, the
 * calls into the slave, its refusals, the FMU state and its serialized form)
 * is the one behind both versions, and each fmi3 function is the FMI 3.0
 * face of the fmi2 function that does the work.  A version script
 * (tooling/native.py) exports only the fmi3 functions from this binary: the
 * fmi2 ones are internal here.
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
 *     sets "time"); the two counts are the slave's (binary_me_counts); on a
 *     co-simulation instance they are refused as below.
 * Status codes are the same numbers in both versions (OK 0 ... Fatal 4).
 * Every other fmi3 function exists and returns fmi3Error with one logged line.
 */
#ifndef FMI3_PYTHON_H
#define FMI3_PYTHON_H

#include "fmi2_python.h" /* the FMI 2.0 core: its entry points are internal in this binary */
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

/* The live instance `instance`, or NULL (an unknown pointer has no logger to say so). */
static inline Instance3 *instance3(fmi3Instance instance) {
    Instance *core = find_instance(instance);
    return core ? (Instance3 *)core->face : NULL;
}

static inline void log3(Instance3 *in, fmi3Status status, const char *category, const char *text) {
    if (in && in->logger) in->logger(in->environment, status, category, text);
}

/* The start of every entry point with an instance: the live Instance3 `in`
 * (else fmi3Error), the function's name and its fmi2 counterpart's for the log. */
#define ENTER(instance, name, fmi2name)         \
    Instance3 *in = instance3(instance);        \
    if (!in) return fmi3Error;                  \
    in->function = name;                        \
    in->core = fmi2name

/* fmi3Error, logged: a function this FMU does not support. */
fmi3Status unsupported(fmi3Instance instance, const char *function);

#endif /* FMI3_PYTHON_H */
