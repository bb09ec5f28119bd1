/*
 * A minimal FMI 2.0 host (co-simulation, and Model Exchange with --model-exchange), compiled by the tests
 * (tests/runtime/test_native_binary.py) to run our FMUs with no Python in the process.
 *
 *   host DIR ID GUID STEPS STEP VRS [--reloads N] [--thread] [--bench N] [--no-uri]
 *        [--inputs VR=VALUE,...] [--refuse VR=VALUE] [--misuse] [--other DIR2 GUID2]
 *        [--model-exchange NX]
 *
 * DIR is an extracted FMU, ID its modelIdentifier, VRS comma-separated Real
 * value references to read.  Per load of the library (1 + --reloads times):
 * dlopen with RTLD_NOW | RTLD_LOCAL (as FMI Library does), instantiate,
 * setup, initialize, STEPS doSteps reading VRS, get/set/serialize/deserialize
 * the FMU state (and check the restored run repeats the values), free,
 * dlclose.  --thread runs each load in a new pthread.  --bench N times N
 * doStep / setReal / getReal calls of 1 and 12 values and prints us per call.
 * --no-uri passes no resource location (the FMU must find its resources).
 * With --inputs, --bench times fmi2SetReal of the inputs instead of VRS.
 * --inputs: before every doStep, one fmi2SetReal of these Real inputs (the
 * value of step i is VALUE * (1 + i / 1000)), after it one fmi2GetReal of VRS,
 * read twice and compared (the binary's stepping fast path, issue 11); prints
 * "trace <step> <values>" per step.  --refuse: after the run, one
 * fmi2SetReal of the input tuple with the value VALUE for VR must be refused
 * (fmi2Error, its message logged) and then a doStep too (error state).
 * --misuse (issue 23 item 14): a foreign pointer (one in memory, one wild)
 * and a freed state as an FMU state, a foreign pointer as an instance; after
 * fmi2FreeInstance, doStep, getReal, setReal and FMU state calls on the freed
 * instance, and fmi2FreeInstance a second time: each must return fmi2Error
 * (fmi2FreeInstance: return) and not crash, and a new instance must not get
 * the freed one's pointer; 40 states and 20 more instances (beyond the
 * binary's first 16 of each) work and are refused once freed; prints
 * "misuse refused".
 * --other (issue 23 item 13): an instance of the FMU in DIR2 (GUID2) made by
 * this same library (its resources given by URI) must refuse the first
 * instance's FMU state, in memory and serialized, with fmi2Error; prints
 * "other refused".
 * --model-exchange NX: instead of the above, instantiate as fmi2ModelExchange,
 * initialize, enter continuous-time mode, set the --inputs once (their VALUE),
 * and integrate NX continuous states
 * with STEPS explicit Euler steps of STEP (fmi2GetDerivatives, fmi2SetTime,
 * fmi2SetContinuousStates, fmi2CompletedIntegratorStep), printing
 * "derivatives <values>" at the start; fmi2DoStep must be refused; then
 * terminate and free.
 * Prints "result <vr>=<value> ..." per load; exit 0 only if all went well.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

static const char *dir, *identifier, *guid, *other_dir, *other_guid;
static int steps, n_vrs, bench, no_uri, n_inputs, refuse_index = -1, misuse, model_exchange_nx;
static double step, refuse_value;
static fmi2ValueReference vrs[64], inputs[64];
static double input_values[64];
static int failed;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    printf("log %s status=%d category=%s: %s\n", name, (int)status, category ? category : "(NULL)", message);
    if (!category) failed = 1; /* a NULL category is a defect */
}

#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (!name) { printf("missing fmi2%s\n", #name); return 1; }
#define CHECK(call) do { fmi2Status s_ = (call); if (s_ != fmi2OK) { \
    printf("%s returned %d\n", #call, (int)s_); return 1; } } while (0)
#define REFUSED(call) do { fmi2Status s_ = (call); if (s_ != fmi2Error) { \
    printf("%s returned %d, not fmi2Error\n", #call, (int)s_); return 1; } } while (0)

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

/* fmi2SetReal of the --inputs at step i (none: nothing). */
static int set_inputs(fmi2SetRealTYPE *SetReal, fmi2Component c, int i) {
    fmi2Real values[64];
    int j;
    for (j = 0; j < n_inputs; ++j) values[j] = input_values[j] * (1.0 + i / 1000.0);
    if (n_inputs && SetReal(c, inputs, (size_t)n_inputs, values) != fmi2OK) {
        printf("fmi2SetReal at step %d failed\n", i);
        return 0;
    }
    return 1;
}

/* fmi2GetReal of VRS twice: the same values (printed as "trace i ..."). */
static int read_twice(fmi2GetRealTYPE *GetReal, fmi2Component c, int i, int print, fmi2Real out[]) {
    fmi2Real again[64];
    int j;
    if (GetReal(c, vrs, (size_t)n_vrs, out) != fmi2OK || GetReal(c, vrs, (size_t)n_vrs, again) != fmi2OK) {
        printf("fmi2GetReal at step %d failed\n", i);
        return 0;
    }
    if (memcmp(out, again, (size_t)n_vrs * sizeof out[0]) != 0) {
        printf("fmi2GetReal twice at step %d differs\n", i);
        return 0;
    }
    if (print) {
        printf("trace %d", i);
        for (j = 0; j < n_vrs; ++j) printf(" %.17g", out[j]);
        printf("\n");
    }
    return 1;
}

/* --model-exchange: explicit Euler through the Model Exchange functions. */
static int run_model_exchange(void *lib, const char *uri, fmi2CallbackFunctions *callbacks) {
    fmi2Real x[64], dx[64], values[64], t = 0.0;
    fmi2Boolean enter_event, terminate;
    fmi2EventInfo info;
    size_t nx = (size_t)model_exchange_nx;
    fmi2Component c;
    int i, j;
    LOAD(Instantiate) LOAD(SetupExperiment) LOAD(EnterInitializationMode) LOAD(ExitInitializationMode)
    LOAD(NewDiscreteStates) LOAD(EnterContinuousTimeMode) LOAD(GetContinuousStates) LOAD(GetDerivatives)
    LOAD(SetTime) LOAD(SetContinuousStates) LOAD(CompletedIntegratorStep) LOAD(GetReal) LOAD(SetReal) LOAD(DoStep)
    LOAD(Terminate) LOAD(FreeInstance)
    if (nx > 64) return 2;
    c = Instantiate("host", fmi2ModelExchange, guid, no_uri ? NULL : uri, callbacks, fmi2False, fmi2False);
    if (!c) { printf("fmi2Instantiate (fmi2ModelExchange) failed\n"); return 1; }
    CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(EnterInitializationMode(c));
    CHECK(ExitInitializationMode(c));
    do CHECK(NewDiscreteStates(c, &info)); while (info.newDiscreteStatesNeeded);
    CHECK(EnterContinuousTimeMode(c));
    if (n_inputs) CHECK(SetReal(c, inputs, (size_t)n_inputs, input_values));
    CHECK(GetContinuousStates(c, x, nx));
    for (i = 0; i < steps; ++i) {
        CHECK(GetDerivatives(c, dx, nx));
        if (i == 0) {
            printf("derivatives");
            for (j = 0; j < (int)nx; ++j) printf(" %.17g", dx[j]);
            printf("\n");
        }
        for (j = 0; j < (int)nx; ++j) x[j] += step * dx[j];
        t += step;
        CHECK(SetTime(c, t));
        CHECK(SetContinuousStates(c, x, nx));
        CHECK(CompletedIntegratorStep(c, fmi2True, &enter_event, &terminate));
        if (enter_event || terminate) { printf("unexpected event\n"); return 1; }
    }
    REFUSED(DoStep(c, t, step, fmi2True));
    CHECK(GetReal(c, vrs, (size_t)n_vrs, values));
    CHECK(Terminate(c));
    FreeInstance(c);
    printf("result");
    for (i = 0; i < n_vrs; ++i) printf(" %u=%.17g", vrs[i], values[i]);
    printf("\n");
    return 0;
}

static int run_once(void) {
    char path[4096], uri[4200];
    void *lib;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    fmi2FMUstate state = NULL, copy = NULL;
    fmi2Real first[64], again[64], t = 0.0;
    size_t size;
    fmi2Byte *bytes;
    int i, k;

    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, identifier);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("dlopen: %s\n", dlerror()); return 1; }
    if (model_exchange_nx) {
        int rc = run_model_exchange(lib, uri, &callbacks);
        if (dlclose(lib) != 0) { printf("dlclose: %s\n", dlerror()); return 1; }
        return rc;
    }
    {
        LOAD(Instantiate) LOAD(SetupExperiment) LOAD(EnterInitializationMode) LOAD(ExitInitializationMode)
        LOAD(DoStep) LOAD(GetReal) LOAD(SetReal) LOAD(GetFMUstate) LOAD(SetFMUstate) LOAD(FreeFMUstate)
        LOAD(SerializedFMUstateSize) LOAD(SerializeFMUstate) LOAD(DeSerializeFMUstate) LOAD(Terminate)
        LOAD(FreeInstance)
        c = Instantiate("host", fmi2CoSimulation, guid, no_uri ? NULL : uri, &callbacks, fmi2False, fmi2False);
        if (!c) { printf("fmi2Instantiate failed\n"); return 1; }
        CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(EnterInitializationMode(c));
        CHECK(ExitInitializationMode(c));
        for (i = 0; i < steps / 2; ++i, t += step) {
            if (!set_inputs(SetReal, c, i)) return 1;
            CHECK(DoStep(c, t, step, fmi2True));
            if (n_inputs && !read_twice(GetReal, c, i, 1, first)) return 1;
        }
        CHECK(GetFMUstate(c, &state));
        CHECK(SerializedFMUstateSize(c, state, &size));
        bytes = malloc(size);
        CHECK(SerializeFMUstate(c, state, bytes, size));
        CHECK(DeSerializeFMUstate(c, bytes, size, &copy));
        free(bytes);
        for (k = 0; k < 2; ++k) {
            double tk = t;
            CHECK(SetFMUstate(c, k == 0 ? state : copy));
            for (i = steps / 2; i < steps; ++i, tk += step) {
                if (!set_inputs(SetReal, c, i)) return 1;
                CHECK(DoStep(c, tk, step, fmi2False));
                if (n_inputs && !read_twice(GetReal, c, i, k == 0, k == 0 ? first : again)) return 1;
            }
            CHECK(GetReal(c, vrs, (size_t)n_vrs, k == 0 ? first : again));
        }
        for (i = 0; i < n_vrs; ++i)
            if (memcmp(&first[i], &again[i], sizeof first[i]) != 0) {
                printf("restored run differs at vr %u: %.17g vs %.17g\n", vrs[i], first[i], again[i]);
                return 1;
            }
        t += step * (steps - steps / 2);
        if (bench > 0) {
            fmi2Real values[12];
            fmi2ValueReference refs[12];
            double t0;
            for (i = 0; i < 12; ++i) refs[i] = vrs[i % n_vrs];
            t0 = now();
            for (i = 0; i < bench; ++i, t += step) CHECK(DoStep(c, t, step, fmi2True));
            printf("bench doStep %.3f\n", (now() - t0) / bench * 1e6);
            for (k = 1; k <= 12; k += 11) {
                t0 = now();
                for (i = 0; i < bench; ++i) CHECK(GetReal(c, refs, (size_t)k, values));
                printf("bench getReal%d %.3f\n", k, (now() - t0) / bench * 1e6);
                if (n_inputs) continue; /* VRS are outputs: the inputs' setReal below */
                t0 = now();
                for (i = 0; i < bench; ++i) CHECK(SetReal(c, refs, (size_t)k, values));
                printf("bench setReal%d %.3f\n", k, (now() - t0) / bench * 1e6);
            }
            if (n_inputs) { /* while stepping, after a doStep: the binary's fast path */
                t0 = now();
                for (i = 0; i < bench; ++i) CHECK(SetReal(c, inputs, (size_t)n_inputs, input_values));
                printf("bench setInputs%d %.3f\n", n_inputs, (now() - t0) / bench * 1e6);
            }
        }
        if (refuse_index >= 0) {
            fmi2Real values[64];
            int j;
            for (j = 0; j < n_inputs; ++j) values[j] = input_values[j];
            values[refuse_index] = refuse_value;
            if (SetReal(c, inputs, (size_t)n_inputs, values) != fmi2Error) {
                printf("fmi2SetReal of %.17g was not refused\n", refuse_value);
                return 1;
            }
            if (DoStep(c, t, step, fmi2True) != fmi2Error) {
                printf("fmi2DoStep after a refusal was not refused\n");
                return 1;
            }
            printf("refused\n");
        }
        if (other_dir) {
            char other_uri[4200];
            fmi2Component o;
            snprintf(other_uri, sizeof other_uri, "file://%s/resources", other_dir);
            o = Instantiate("other", fmi2CoSimulation, other_guid, other_uri, &callbacks, fmi2False, fmi2False);
            if (!o) { printf("fmi2Instantiate of the other FMU failed\n"); return 1; }
            CHECK(SetupExperiment(o, fmi2False, 0.0, 0.0, fmi2False, 0.0));
            CHECK(EnterInitializationMode(o));
            CHECK(ExitInitializationMode(o));
            REFUSED(SetFMUstate(o, state));                   /* in memory */
            REFUSED(SerializedFMUstateSize(o, state, &size));
            CHECK(SerializedFMUstateSize(c, state, &size));   /* serialized */
            bytes = malloc(size);
            CHECK(SerializeFMUstate(c, state, bytes, size));
            {
                fmi2FMUstate into = NULL;
                fmi2Status s_ = DeSerializeFMUstate(o, bytes, size, &into);
                free(bytes);
                if (s_ != fmi2Error || into) { printf("the other FMU took the state (%d)\n", (int)s_); return 1; }
            }
            CHECK(DoStep(o, 0.0, step, fmi2True));            /* refusals leave it working */
            CHECK(Terminate(o));
            FreeInstance(o);
            printf("other refused\n");
        }
        if (misuse) {
            int local = 0;
            fmi2FMUstate foreign = &local, wild = (fmi2FMUstate)(size_t)0x10, stale = copy, kept = NULL;
            fmi2Real values[64];
            REFUSED(SetFMUstate(c, foreign));
            REFUSED(SetFMUstate(c, wild));
            REFUSED(SerializedFMUstateSize(c, foreign, &size));
            REFUSED(FreeFMUstate(c, &foreign));
            REFUSED(GetFMUstate(c, &wild));                   /* an overwrite of a wild state */
            CHECK(FreeFMUstate(c, &copy));
            REFUSED(SetFMUstate(c, stale));                   /* freed */
            REFUSED(FreeFMUstate(c, &stale));
            CHECK(SetFMUstate(c, state));                     /* the live one still works */
            REFUSED(DoStep((fmi2Component)&local, t, step, fmi2True));
            REFUSED(GetReal((fmi2Component)(size_t)0x10, vrs, (size_t)n_vrs, values));
            {   /* beyond the pools' first chunks (16 slots): 40 states, 20 more instances */
                fmi2FMUstate many_states[40];
                fmi2Component many[20];
                int j;
                for (j = 0; j < 40; ++j) {
                    many_states[j] = NULL;
                    CHECK(GetFMUstate(c, &many_states[j]));
                }
                for (j = 0; j < 40; ++j) CHECK(SetFMUstate(c, many_states[j]));
                for (j = 0; j < 20; ++j) {
                    many[j] = Instantiate("many", fmi2CoSimulation, guid, no_uri ? NULL : uri, &callbacks,
                                          fmi2False, fmi2False);
                    if (!many[j]) { printf("instance %d of many failed\n", j); return 1; }
                    CHECK(SetupExperiment(many[j], fmi2False, 0.0, 0.0, fmi2False, 0.0));
                }
                for (j = 0; j < 20; ++j) FreeInstance(many[j]);
                REFUSED(SetupExperiment(many[19], fmi2False, 0.0, 0.0, fmi2False, 0.0));
                stale = many_states[39];
                for (j = 0; j < 40; ++j) CHECK(FreeFMUstate(c, &many_states[j]));
                REFUSED(SetFMUstate(c, stale));
            }
            CHECK(GetFMUstate(c, &kept));                     /* freed with the instance */
            CHECK(Terminate(c));
            FreeInstance(c);
            REFUSED(DoStep(c, t, step, fmi2True));            /* after free */
            REFUSED(GetReal(c, vrs, (size_t)n_vrs, values));
            REFUSED(SetReal(c, vrs, (size_t)n_vrs, values));
            REFUSED(SetFMUstate(c, state));
            REFUSED(GetFMUstate(c, &kept));
            FreeInstance(c);                                  /* twice: ignored */
            FreeInstance((fmi2Component)&local);
            FreeInstance((fmi2Component)(size_t)0x10);
            {   /* a new instance does not take the freed one's place */
                fmi2Component next = Instantiate("next", fmi2CoSimulation, guid, no_uri ? NULL : uri, &callbacks,
                                                 fmi2False, fmi2False);
                if (!next || next == c) { printf("a new instance took the freed one's pointer\n"); return 1; }
                REFUSED(DoStep(c, t, step, fmi2True));
                FreeInstance(next);
            }
            printf("misuse refused\n");
        } else {
            CHECK(FreeFMUstate(c, &state));
            CHECK(FreeFMUstate(c, &copy));
            CHECK(Terminate(c));
            FreeInstance(c);
        }
        printf("result");
        for (i = 0; i < n_vrs; ++i) printf(" %u=%.17g", vrs[i], first[i]);
        printf("\n");
    }
    if (dlclose(lib) != 0) { printf("dlclose: %s\n", dlerror()); return 1; }
    return 0;
}

static void *thread_main(void *arg) {
    *(int *)arg = run_once();
    return NULL;
}

int main(int argc, char **argv) {
    int reloads = 0, threaded = 0, i, rc = 0;
    char *list, *token;
    if (argc < 7) {
        fprintf(stderr, "usage: host DIR ID GUID STEPS STEP VRS [--reloads N] [--thread] [--bench N] [--no-uri] "
                        "[--inputs VR=VALUE,...] [--refuse VR=VALUE] [--misuse] [--other DIR2 GUID2] "
                        "[--model-exchange NX]\n");
        return 2;
    }
    dir = argv[1], identifier = argv[2], guid = argv[3], steps = atoi(argv[4]), step = atof(argv[5]);
    list = strdup(argv[6]);
    for (token = strtok(list, ","); token && n_vrs < 64; token = strtok(NULL, ","))
        vrs[n_vrs++] = (fmi2ValueReference)strtoul(token, NULL, 10);
    free(list);
    for (i = 7; i < argc; ++i) {
        if (strcmp(argv[i], "--reloads") == 0 && i + 1 < argc) reloads = atoi(argv[++i]);
        else if (strcmp(argv[i], "--thread") == 0) threaded = 1;
        else if (strcmp(argv[i], "--bench") == 0 && i + 1 < argc) bench = atoi(argv[++i]);
        else if (strcmp(argv[i], "--no-uri") == 0) no_uri = 1;
        else if (strcmp(argv[i], "--misuse") == 0) misuse = 1;
        else if (strcmp(argv[i], "--model-exchange") == 0 && i + 1 < argc) model_exchange_nx = atoi(argv[++i]);
        else if (strcmp(argv[i], "--other") == 0 && i + 2 < argc) other_dir = argv[++i], other_guid = argv[++i];
        else if (strcmp(argv[i], "--inputs") == 0 && i + 1 < argc) {
            list = strdup(argv[++i]);
            for (token = strtok(list, ","); token && n_inputs < 64; token = strtok(NULL, ",")) {
                char *eq = strchr(token, '=');
                if (!eq) return 2;
                inputs[n_inputs] = (fmi2ValueReference)strtoul(token, NULL, 10);
                input_values[n_inputs++] = atof(eq + 1);
            }
            free(list);
        } else if (strcmp(argv[i], "--refuse") == 0 && i + 1 < argc) {
            char *eq = strchr(argv[++i], '=');
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
            int j;
            if (!eq) return 2;
            refuse_value = strtod(eq + 1, NULL);
            for (j = 0; j < n_inputs; ++j)
                if (inputs[j] == vr) refuse_index = j;
            if (refuse_index < 0) return 2;
        }
    }
    for (i = 0; i <= reloads && rc == 0; ++i) {
        if (threaded) {
            pthread_t thread;
            if (pthread_create(&thread, NULL, thread_main, &rc) != 0 || pthread_join(thread, NULL) != 0) rc = 1;
        } else {
            rc = run_once();
        }
    }
    fflush(stdout);
    return rc || failed;
}
