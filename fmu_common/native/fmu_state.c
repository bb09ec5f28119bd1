/*
 * fmu_state.c -- fmi2GetFMUstate ... fmi2DeSerializeFMUstate.
 *
 * An fmi2FMUstate is a State (known pointers, fmi2_python.h) holding the slave's
 * state object (its _get_fmu_state or _fmu_state_from_bytes).  A state is
 * used only by instances of its owner's FMU (the same GUID); any other, or a
 * pointer that is no live State, is refused with one line.  Serialized, a
 * state is a header naming the FMU and the build, then the slave's bytes
 * (_fmu_state_to_bytes):
 *
 *     "fmi2_python FMU state 1\n" "guid=<GUID>\n" "build=<build hash>\n" "\n" <bytes>
 *
 * GUID: the FMU's (pythonfmu makes a new one with every build); build hash:
 * the binary's (tooling.native.fingerprint, passed as -DFMI2_PYTHON_BUILD).
 * fmi2DeSerializeFMUstate refuses bytes without that header, or of another
 * FMU or build, naming both.
 */
#include "fmi2_python.h"

#ifndef FMI2_PYTHON_BUILD
#define FMI2_PYTHON_BUILD "unrecorded" /* compiled outside tooling/native.py */
#endif
#define STATE_MAGIC "fmi2_python FMU state 1\n"
#define SHOWN_FIELD 100 /* at most this many bytes of a foreign header field are logged */

/* The live state `s` of this instance's FMU, or NULL (logged). */
static State *known_state(Instance *in, fmi2FMUstate s, const char *function) {
    State *state = find_state(s);
    if (!state) {
        log_message(in, fmi2Error, "logStatusError",
                    "%s: %p is not a live FMU state of this FMU's binary (one that its fmi2GetFMUstate or "
                    "fmi2DeSerializeFMUstate made and fmi2FreeFMUstate did not free): refused",
                    function, s);
        return NULL;
    }
    if (strcmp(state->owner->guid, in->guid) != 0) {
        log_message(in, fmi2Error, "logStatusError",
                    "%s: the FMU state is of the FMU with GUID %s, this instance is of the FMU with GUID %s: "
                    "refused", function, state->owner->guid, in->guid);
        return NULL;
    }
    return state;
}

/* Release a state's Python objects: GIL held. */
static void clear_state(State *state) {
    if (state->value) p_Py_DecRef(state->value);
    if (state->bytes) p_Py_DecRef(state->bytes);
    state->value = state->bytes = NULL;
}

/* Store `value` (consumed) in *FMUstate: a new state, or (FMI 2.0) the
 * non-NULL one given, overwritten, which becomes this instance's.  GIL held. */
static fmi2Status store_state(Instance *in, fmi2FMUstate *FMUstate, PyObject *value, const char *function) {
    State *state = *FMUstate ? known_state(in, *FMUstate, function) : (State *)pool_take(&state_pool);
    if (!state) {
        if (!*FMUstate) log_message(in, fmi2Error, "logStatusError", "%s: out of memory", function);
        p_Py_DecRef(value);
        return fmi2Error;
    }
    if (*FMUstate) {
        clear_state(state);
        pthread_mutex_lock(&state_pool.lock);
        state->owner = in;
        pthread_mutex_unlock(&state_pool.lock);
        state->value = value;
        return fmi2OK;
    }
    state->owner = in;
    state->value = value;
    pool_publish(&state_pool, &state->slot);
    *FMUstate = state;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    PyObject *method, *value;
    Call k;
    CHECK_INSTANCE(c, "fmi2GetFMUstate")
    if (!FMUstate) return fmi2Error;
    if (*FMUstate && !known_state(in, *FMUstate, "fmi2GetFMUstate")) return fmi2Error;
    if (begin_call(&k, in, "fmi2GetFMUstate", CALL_SEES_INPUTS)) {
        method = checked(&k, p_PyObject_GetAttrString(in->slave, "_get_fmu_state"));
        value = method ? checked(&k, call(method, NULL, 0)) : NULL;
        if (method) p_Py_DecRef(method);
        if (value) k.status = store_state(in, FMUstate, value, "fmi2GetFMUstate");
    }
    return end_call(&k);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    State *state;
    Call k;
    CHECK_INSTANCE(c, "fmi2SetFMUstate")
    if (!FMUstate) {
        log_text(in, fmi2Error, "logStatusError", "fmi2SetFMUstate: the FMU state is NULL");
        return fmi2Error;
    }
    if (!(state = known_state(in, FMUstate, "fmi2SetFMUstate"))) return fmi2Error;
    if (begin_call(&k, in, "fmi2SetFMUstate", CALL_CHANGES_STATE)) call_method(&k, "_set_fmu_state", &state->value, 1);
    return end_call(&k);
}

/* Only the state's references are released (no call of the slave's). */
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    PyGILState_STATE gil;
    State *state;
    CHECK_INSTANCE(c, "fmi2FreeFMUstate")
    if (!FMUstate || !*FMUstate) return fmi2OK;
    if (!(state = known_state(in, *FMUstate, "fmi2FreeFMUstate"))) return fmi2Error;
    if (!pool_retire(&state_pool, &state->slot)) return fmi2Error; /* freed by another thread just now */
    gil = enter_python();
    clear_state(state);
    leave_python(gil);
    pool_give_back(&state_pool, &state->slot);
    *FMUstate = NULL;
    return fmi2OK;
}

/* The serialized state (header and the slave's bytes), cached in the state
 * for the Size/Serialize pair (borrowed), or NULL with k->status set. */
static PyObject *state_bytes(Call *k, State *state) {
    Instance *in = k->in;
    PyObject *method, *payload, *bytes = NULL;
    char *data, *buffer;
    Py_ssize_t n;
    size_t header;
    if (state->bytes) return state->bytes;
    method = checked(k, p_PyObject_GetAttrString(in->slave, "_fmu_state_to_bytes"));
    payload = method ? checked(k, call(method, &state->value, 1)) : NULL;
    if (method) p_Py_DecRef(method);
    if (!payload) return NULL;
    if (p_PyBytes_AsStringAndSize(payload, &data, &n) != 0) {
        p_Py_DecRef(payload);
        failed(k);
        return NULL;
    }
    header = strlen(STATE_MAGIC) + strlen("guid=\nbuild=\n\n") + strlen(in->guid) + strlen(FMI2_PYTHON_BUILD);
    buffer = malloc(header + (size_t)n + 1);
    if (buffer) {
        sprintf(buffer, "%sguid=%s\nbuild=%s\n\n", STATE_MAGIC, in->guid, FMI2_PYTHON_BUILD);
        memcpy(buffer + header, data, (size_t)n);
        bytes = p_PyBytes_FromStringAndSize(buffer, (Py_ssize_t)(header + (size_t)n));
        free(buffer);
    }
    p_Py_DecRef(payload);
    if (!bytes && p_PyErr_Occurred()) {
        failed(k);
    } else if (!bytes) {
        log_message(in, fmi2Error, "logStatusError", "%s: out of memory", k->function);
        k->status = fmi2Error;
    }
    if (!bytes) return NULL;
    state->bytes = bytes;
    return bytes;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    PyObject *bytes;
    State *state;
    char *data;
    Py_ssize_t n;
    Call k;
    CHECK_INSTANCE(c, "fmi2SerializedFMUstateSize")
    if (!FMUstate || !size) return fmi2Error;
    if (!(state = known_state(in, FMUstate, "fmi2SerializedFMUstateSize"))) return fmi2Error;
    begin_call(&k, in, "fmi2SerializedFMUstateSize", CALL_PLAIN);
    bytes = state_bytes(&k, state);
    if (bytes && p_PyBytes_AsStringAndSize(bytes, &data, &n) == 0) *size = (size_t)n;
    else if (bytes) failed(&k);
    return end_call(&k);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    PyObject *bytes;
    State *state;
    char *data;
    Py_ssize_t n;
    Call k;
    CHECK_INSTANCE(c, "fmi2SerializeFMUstate")
    if (!FMUstate || !serializedState) return fmi2Error;
    if (!(state = known_state(in, FMUstate, "fmi2SerializeFMUstate"))) return fmi2Error;
    begin_call(&k, in, "fmi2SerializeFMUstate", CALL_PLAIN);
    bytes = state_bytes(&k, state);
    if (bytes && p_PyBytes_AsStringAndSize(bytes, &data, &n) == 0) {
        if ((size_t)n > size) {
            log_message(in, fmi2Error, "logStatusError",
                        "fmi2SerializeFMUstate: buffer of %zu bytes is too small for the state (%zd bytes)",
                        size, n);
            k.status = fmi2Error;
        } else {
            memcpy(serializedState, data, (size_t)n);
        }
    } else if (bytes) {
        failed(&k);
    }
    return end_call(&k);
}

/* "<key><value>\n" at *at (before end): the value and its length, *at moved
 * past the line; NULL if the line is not there. */
static const char *header_field(const char **at, const char *end, const char *key, size_t *n) {
    size_t k = strlen(key);
    const char *value = *at, *newline;
    if ((size_t)(end - value) < k || memcmp(value, key, k) != 0) return NULL;
    value += k;
    newline = memchr(value, '\n', (size_t)(end - value));
    if (!newline) return NULL;
    *n = (size_t)(newline - value);
    *at = newline + 1;
    return value;
}

static int field_is(const char *field, size_t n, const char *expected) {
    return n == strlen(expected) && memcmp(field, expected, n) == 0;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    PyObject *method, *bytes, *value;
    Call k;
    const char *at = serializedState, *end = serializedState + size, *guid = NULL, *build = NULL;
    size_t guid_n = 0, build_n = 0, magic = strlen(STATE_MAGIC);
    CHECK_INSTANCE(c, "fmi2DeSerializeFMUstate")
    if (!serializedState || !FMUstate) return fmi2Error;
    if (*FMUstate && !known_state(in, *FMUstate, "fmi2DeSerializeFMUstate")) return fmi2Error;
    if (size >= magic && memcmp(at, STATE_MAGIC, magic) == 0) {
        at += magic;
        guid = header_field(&at, end, "guid=", &guid_n);
        build = guid ? header_field(&at, end, "build=", &build_n) : NULL;
    }
    if (!build || at == end || *at++ != '\n') {
        log_message(in, fmi2Error, "logStatusError",
                    "fmi2DeSerializeFMUstate: the %zu bytes are not an FMU state serialized by this project's "
                    "binary (no '%.*s' header naming the FMU's GUID and build): refused",
                    size, (int)(magic - 1), STATE_MAGIC);
        return fmi2Error;
    }
    if (!field_is(guid, guid_n, in->guid) || !field_is(build, build_n, FMI2_PYTHON_BUILD)) {
        log_message(in, fmi2Error, "logStatusError",
                    "fmi2DeSerializeFMUstate: the state was saved by the FMU with GUID %.*s (binary build %.*s), "
                    "this is the FMU with GUID %s (binary build %s): a state is restored only by the FMU and "
                    "build that saved it",
                    (int)(guid_n < SHOWN_FIELD ? guid_n : SHOWN_FIELD), guid,
                    (int)(build_n < SHOWN_FIELD ? build_n : SHOWN_FIELD), build, in->guid, FMI2_PYTHON_BUILD);
        return fmi2Error;
    }
    begin_call(&k, in, "fmi2DeSerializeFMUstate", CALL_PLAIN);
    bytes = checked(&k, p_PyBytes_FromStringAndSize(at, (Py_ssize_t)(end - at)));
    method = bytes ? checked(&k, p_PyObject_GetAttrString(in->slave, "_fmu_state_from_bytes")) : NULL;
    value = method ? checked(&k, call(method, &bytes, 1)) : NULL;
    if (method) p_Py_DecRef(method);
    if (bytes) p_Py_DecRef(bytes);
    if (value) k.status = store_state(in, FMUstate, value, "fmi2DeSerializeFMUstate");
    return end_call(&k);
}
