/*
 * A minimal FMI 3.0 co-simulation host, compiled by tests/fmus/test_fmi3.py to run
 * the FMI 3.0 FMUs with no Python in the process (run with an empty environment).
 *
 *   host3 DIR ID TOKEN STEPS STEP VRS
 *
 * DIR is an extracted FMU, ID its modelIdentifier, TOKEN its
 * instantiationToken, VRS comma-separated Float64 value references to read.
 * dlopen binaries/x86_64-linux/ID.so with RTLD_NOW | RTLD_LOCAL,
 * fmi3InstantiateCoSimulation (resource path DIR/resources/), initialize,
 * STEPS fmi3DoStep reading VRS; then an FMU state: get, two more steps,
 * set it back and step again (the same values), serialize, deserialize, set
 * and step again (the same values); fmi3EnterEventMode must be refused with
 * fmi3Error and a logged message; free the states, terminate, free; then
 * calls on the freed instance and on a foreign pointer must be fmi3Error, a
 * second fmi3FreeInstance must be ignored; dlclose.
 * Prints "result <vr>=<value> ..." and exits 0 only if all went well.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

static int errors_logged;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    if (status >= fmi3Error) errors_logged++;
    fprintf(stderr, "[%d] %s: %s\n", (int)status, category ? category : "(null)", message ? message : "(null)");
}

#define FAIL(...) do { fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); return 1; } while (0)
#define LOAD(type, name)                                                              \
    type##TYPE *name = (type##TYPE *)dlsym(lib, #type);                               \
    if (!name) FAIL("missing %s", #type)

int main(int argc, char **argv) {
    char path[4096], resources[4096];
    fmi3ValueReference vrs[64];
    fmi3Float64 values[64], later[64], again[64];
    size_t n = 0, i, size = 0;
    int steps, k;
    double h, t = 0.0;
    char *refs, *tok;
    void *lib;
    fmi3Instance in;
    fmi3FMUState state = NULL, restored = NULL;
    fmi3Byte *bytes;
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    if (argc != 7) FAIL("usage: host3 DIR ID TOKEN STEPS STEP VRS");
    steps = atoi(argv[4]);
    h = atof(argv[5]);
    refs = strdup(argv[6]);
    for (tok = strtok(refs, ","); tok && n < 64; tok = strtok(NULL, ",")) vrs[n++] = (fmi3ValueReference)atoi(tok);
    free(refs);
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", argv[1], argv[2]);
    snprintf(resources, sizeof resources, "%s/resources/", argv[1]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) FAIL("dlopen: %s", dlerror());
    {
        LOAD(fmi3InstantiateCoSimulation, instantiate);
        LOAD(fmi3EnterInitializationMode, enter_init);
        LOAD(fmi3ExitInitializationMode, exit_init);
        LOAD(fmi3DoStep, do_step);
        LOAD(fmi3GetFloat64, get_float64);
        LOAD(fmi3GetFMUState, get_state);
        LOAD(fmi3SetFMUState, set_state);
        LOAD(fmi3FreeFMUState, free_state);
        LOAD(fmi3SerializedFMUStateSize, state_size);
        LOAD(fmi3SerializeFMUState, serialize);
        LOAD(fmi3DeserializeFMUState, deserialize);
        LOAD(fmi3EnterEventMode, enter_event_mode);
        LOAD(fmi3Terminate, terminate_fmu);
        LOAD(fmi3FreeInstance, free_instance);
        LOAD(fmi3GetVersion, get_version);
        if (strcmp(get_version(), "3.0") != 0) FAIL("fmi3GetVersion: %s", get_version());
        in = instantiate("host3", argv[3], resources, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL,
                         logger, NULL);
        if (!in) FAIL("fmi3InstantiateCoSimulation returned NULL");
        if (enter_init(in, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK) FAIL("fmi3EnterInitializationMode");
        if (exit_init(in) != fmi3OK) FAIL("fmi3ExitInitializationMode");
        for (k = 0; k < steps; ++k, t += h) {
            if (do_step(in, t, h, fmi3True, &event, &terminate, &early, &last) != fmi3OK) FAIL("fmi3DoStep %d", k);
            if (event || terminate || early || last != t + h) FAIL("fmi3DoStep %d: flags or time", k);
        }
        if (get_float64(in, vrs, n, values, n) != fmi3OK) FAIL("fmi3GetFloat64");
        if (get_state(in, &state) != fmi3OK) FAIL("fmi3GetFMUState");
        for (k = 0; k < 2; ++k)
            if (do_step(in, t + k * h, h, fmi3False, &event, &terminate, &early, &last) != fmi3OK) FAIL("step");
        if (get_float64(in, vrs, n, later, n) != fmi3OK) FAIL("fmi3GetFloat64");
        if (set_state(in, state) != fmi3OK) FAIL("fmi3SetFMUState");
        for (k = 0; k < 2; ++k)
            if (do_step(in, t + k * h, h, fmi3False, &event, &terminate, &early, &last) != fmi3OK) FAIL("step");
        if (get_float64(in, vrs, n, again, n) != fmi3OK || memcmp(later, again, n * sizeof later[0]) != 0)
            FAIL("the restored state did not repeat the steps");
        if (state_size(in, state, &size) != fmi3OK || size == 0) FAIL("fmi3SerializedFMUStateSize");
        bytes = malloc(size);
        if (!bytes) FAIL("malloc");
        if (serialize(in, state, bytes, size) != fmi3OK) FAIL("fmi3SerializeFMUState");
        if (deserialize(in, bytes, size, &restored) != fmi3OK) FAIL("fmi3DeserializeFMUState");
        free(bytes);
        if (set_state(in, restored) != fmi3OK) FAIL("fmi3SetFMUState (deserialized)");
        for (k = 0; k < 2; ++k)
            if (do_step(in, t + k * h, h, fmi3False, &event, &terminate, &early, &last) != fmi3OK) FAIL("step");
        if (get_float64(in, vrs, n, again, n) != fmi3OK || memcmp(later, again, n * sizeof later[0]) != 0)
            FAIL("the deserialized state did not repeat the steps");
        errors_logged = 0;
        if (enter_event_mode(in) != fmi3Error || errors_logged != 1) FAIL("fmi3EnterEventMode not refused");
        if (free_state(in, &state) != fmi3OK || free_state(in, &restored) != fmi3OK) FAIL("fmi3FreeFMUState");
        if (state || restored) FAIL("fmi3FreeFMUState left a pointer");
        if (terminate_fmu(in) != fmi3OK) FAIL("fmi3Terminate");
        free_instance(in);
        if (do_step(in, t, h, fmi3False, &event, &terminate, &early, &last) != fmi3Error ||
            get_float64(in, vrs, n, again, n) != fmi3Error ||
            do_step((fmi3Instance)&errors_logged, t, h, fmi3False, &event, &terminate, &early, &last) != fmi3Error ||
            get_state((fmi3Instance)vrs, &state) != fmi3Error)
            FAIL("a freed or foreign instance was not refused");
        free_instance(in);
        free_instance((fmi3Instance)&errors_logged);
    }
    if (dlclose(lib) != 0) FAIL("dlclose: %s", dlerror());
    printf("result");
    for (i = 0; i < n; ++i) printf(" %u=%.17g", (unsigned)vrs[i], values[i]);
    printf("\n");
    return 0;
}
