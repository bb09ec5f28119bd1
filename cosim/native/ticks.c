/* The master's hot loop in C: step FMI 2.0 and FMI 3.0 co-simulation FMUs
 * base tick after base tick.
 *
 * cosim.master builds one Stepper per run segment from its own records (the
 * FMUs' function pointers, component pointers, value-reference arrays and
 * value buffers, all owned by cosim.instance.FastPath objects that outlive
 * the Stepper; the Stepper keeps a reference to them in `keep`).  Stepper.run
 * does, per base tick k (time t = start + k * base), what the Python loop of
 * cosim.master does with the schedule of cosim.master._schedule:
 *
 *   Gauss-Seidel: for each FMU due (k % ratio == 0), in stepping order:
 *       copy the connected outputs into its input buffer, fmi2SetReal (when
 *       it has connected inputs), fmi2DoStep(t, h), fmi2GetReal (when it has
 *       outputs read); for an FMI 3.0 FMU fmi3SetFloat64, fmi3DoStep and
 *       fmi3GetFloat64 (nValues = the count: no variable is an array), and
 *       fmi3DoStep's four results ignored, as the Python loop ignores them.
 *   Jacobi: every FMU due copies, sets and steps; then every FMU due reads.
 *   At the end of a tick whose k + 1 is a multiple of record_every: one row
 *   of the recorder's chunk (time, copies of held outputs, FMI reads).
 *
 * It hands control back (the returned tuple names why) before a tick at
 * which an FMU with event actions on its inputs is due (Python steps it),
 * at a sample when the row limit is reached (Python samples that row), on a
 * status worse than fmi2Warning (Python raises the error; fmi3Status has
 * fmi2Status's values 0..4), and on a pending
 * signal (the exception propagates; Stepper.k says where), checked before
 * each tick and after a refused call (a Ctrl-C inside an FMU's Python comes
 * back as a refusal with the interrupt pending: the interrupt wins, as in
 * the Python loop).  The same doubles
 * as the Python loop, bit for bit: the times are computed by the same
 * operations, the values are copied, never computed.
 *
 * The GIL is held throughout (the FMUs' binary takes it recursively).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include <string.h>
#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

enum { DONE = 0, PYTHON_TICK = 1, SAMPLE = 2, STEP_FAILED = 3, READ_FAILED = 4 };
enum { CALL_SET = 0, CALL_STEP = 1, CALL_GET = 2 };
/* the getters of the read kinds: cosim.instance.READ_GETTERS */
enum { READ_REAL = 0, READ_INTEGER = 1, READ_BOOLEAN = 2, READ_FLOAT64 = 3, READ_INT32 = 4,
       READ_BOOLEAN3 = 5 };

typedef char fmi3_status_is_fmi2_status[fmi3OK == (int)fmi2OK && fmi3Warning == (int)fmi2Warning
                                        && fmi3Discard == (int)fmi2Discard ? 1 : -1];
typedef char fmi3_references_are_fmi2_references[
    sizeof(fmi3ValueReference) == sizeof(fmi2ValueReference) ? 1 : -1];
typedef char fmi3_int32_is_fmi2_integer[sizeof(fmi3Int32) == sizeof(fmi2Integer) ? 1 : -1];

typedef struct {
    void *component;            /* fmi2Component or fmi3Instance */
    int fmi3;                   /* FMI 3.0: fmi3SetFloat64, fmi3DoStep, fmi3GetFloat64 */
    void *set_real;
    void *do_step;
    void *get_real;
    const fmi2ValueReference *in_vrs;
    fmi2Real *inputs;
    size_t n_in;
    const fmi2ValueReference *out_vrs;
    fmi2Real *outputs;
    size_t n_out;
    double h;
    long long ratio;
    int python;                 /* event actions on its inputs: Python steps it */
    int sets;                   /* connected inputs: fmi2SetReal before the step */
    Py_ssize_t copy0, n_copy;   /* its hand-over copies in Stepper.copies */
} Fmu;

typedef struct {                /* inputs[j] = src[i] */
    const fmi2Real *src;
    Py_ssize_t i, j;
} Copy;

typedef struct {                /* row[col] = src[i] */
    const fmi2Real *src;
    Py_ssize_t i, col;
} RowCopy;

typedef struct {                /* one FMI read of a sample into row[positions] */
    int kind;
    void *function;
    void *component;            /* fmi2Component or fmi3Instance */
    const fmi2ValueReference *vrs;
    size_t n;
    void *buffer;
    Py_ssize_t pos0;            /* its positions in Stepper.positions */
} Read;

typedef struct {
    PyObject_HEAD
    int jacobi;
    double start, base;
    long long record_every;
    Py_ssize_t width;           /* row length: time + recorded columns */
    Py_ssize_t n_fmu, n_copy, n_row_copy, n_read, n_pos;
    Fmu *fmus;
    Copy *copies;
    RowCopy *row_copies;
    Read *reads;
    Py_ssize_t *positions;
    Py_ssize_t *due;            /* scratch: indices of the FMUs due at a tick */
    PyObject *keep;
    long long k;                /* the tick being worked on when run() stopped */
    Py_ssize_t row;             /* the rows filled when run() stopped */
} Stepper;

static void Stepper_dealloc(Stepper *self) {
    PyMem_Free(self->fmus);
    PyMem_Free(self->copies);
    PyMem_Free(self->row_copies);
    PyMem_Free(self->reads);
    PyMem_Free(self->positions);
    PyMem_Free(self->due);
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* A non-null address from a Python int (0 or a negative int refused). */
static void *address(PyObject *item, const char *what) {
    void *p;
    if (!PyLong_Check(item)) {
        PyErr_Format(PyExc_TypeError, "Stepper: %s must be an int address", what);
        return NULL;
    }
    p = PyLong_AsVoidPtr(item);
    if (p == NULL && !PyErr_Occurred())
        PyErr_Format(PyExc_ValueError, "Stepper: %s is a null address", what);
    return p;
}

/* Item i of a tuple as a Py_ssize_t in [lo, hi). */
static int index_in(PyObject *tuple, Py_ssize_t i, Py_ssize_t lo, Py_ssize_t hi,
                    const char *what, Py_ssize_t *out) {
    Py_ssize_t v = PyLong_AsSsize_t(PyTuple_GET_ITEM(tuple, i));
    if (v == -1 && PyErr_Occurred())
        return -1;
    if (v < lo || v >= hi) {
        PyErr_Format(PyExc_ValueError, "Stepper: %s = %zd is outside [%zd, %zd)", what, v, lo, hi);
        return -1;
    }
    *out = v;
    return 0;
}

static PyObject *tuple_of(PyObject *seq, Py_ssize_t n, const char *what) {
    if (!PyTuple_Check(seq) || PyTuple_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_TypeError, "Stepper: %s must be a tuple of %zd items", what, n);
        return NULL;
    }
    return seq;
}

/* fmus: tuple of (component, set, step, get, input vrs, inputs, n_in, output
 *       vrs, outputs, n_out, fmi_version, h, ratio, python, copies): the first
 *       eleven cosim.fast_path.FastPath.native (set, step, get: fmi2SetReal,
 *       fmi2DoStep, fmi2GetReal for fmi_version 2; fmi3SetFloat64, fmi3DoStep,
 *       fmi3GetFloat64 for 3), copies a tuple of (source FMU index, output
 *       index, input index);
 * row_copies: tuple of (column, FMU index, output index);
 * reads: tuple of (kind, getter, component, vrs, buffer, positions);
 * width: time + recorded columns; keep: the objects owning the memory. */
static int Stepper_init(Stepper *self, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"fmus", "row_copies", "reads", "jacobi", "start", "base",
                             "record_every", "width", "keep", NULL};
    PyObject *fmus, *row_copies, *reads, *keep;
    int jacobi;
    double start, base;
    long long record_every;
    Py_ssize_t width, n_copy = 0, n_pos = 0, i, c;

    if (self->fmus != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Stepper: already initialized");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O!O!O!pddLnO", kwlist, &PyTuple_Type, &fmus,
                                     &PyTuple_Type, &row_copies, &PyTuple_Type, &reads, &jacobi,
                                     &start, &base, &record_every, &width, &keep))
        return -1;
    if (record_every <= 0 || width < 1 || PyTuple_GET_SIZE(fmus) == 0) {
        PyErr_SetString(PyExc_ValueError,
                        "Stepper: record_every and width must be positive, fmus not empty");
        return -1;
    }
    self->jacobi = jacobi;
    self->start = start;
    self->base = base;
    self->record_every = record_every;
    self->width = width;
    self->n_fmu = PyTuple_GET_SIZE(fmus);
    self->n_row_copy = PyTuple_GET_SIZE(row_copies);
    self->n_read = PyTuple_GET_SIZE(reads);
    for (i = 0; i < self->n_fmu; i++) {
        PyObject *f = tuple_of(PyTuple_GET_ITEM(fmus, i), 15, "an FMU record");
        if (f == NULL)
            return -1;
        if (!PyTuple_Check(PyTuple_GET_ITEM(f, 14))) {
            PyErr_SetString(PyExc_TypeError, "Stepper: an FMU's copies must be a tuple");
            return -1;
        }
        n_copy += PyTuple_GET_SIZE(PyTuple_GET_ITEM(f, 14));
    }
    for (i = 0; i < self->n_read; i++) {
        PyObject *r = tuple_of(PyTuple_GET_ITEM(reads, i), 6, "a read");
        if (r == NULL)
            return -1;
        if (!PyTuple_Check(PyTuple_GET_ITEM(r, 5)) || PyTuple_GET_SIZE(PyTuple_GET_ITEM(r, 5)) == 0) {
            PyErr_SetString(PyExc_TypeError, "Stepper: a read's positions must be a non-empty tuple");
            return -1;
        }
        n_pos += PyTuple_GET_SIZE(PyTuple_GET_ITEM(r, 5));
    }
    self->n_copy = n_copy;
    self->n_pos = n_pos;
    self->fmus = PyMem_Calloc((size_t)self->n_fmu, sizeof(Fmu));
    self->due = PyMem_Calloc((size_t)self->n_fmu, sizeof(Py_ssize_t));
    self->copies = PyMem_Calloc((size_t)n_copy + 1, sizeof(Copy));
    self->row_copies = PyMem_Calloc((size_t)self->n_row_copy + 1, sizeof(RowCopy));
    self->reads = PyMem_Calloc((size_t)self->n_read + 1, sizeof(Read));
    self->positions = PyMem_Calloc((size_t)n_pos + 1, sizeof(Py_ssize_t));
    if (!self->fmus || !self->due || !self->copies || !self->row_copies || !self->reads
        || !self->positions) {
        PyErr_NoMemory();
        return -1;
    }
    /* the FMUs (sizes first: copies index other FMUs' outputs) */
    for (i = 0; i < self->n_fmu; i++) {
        PyObject *f = PyTuple_GET_ITEM(fmus, i);
        Fmu *m = &self->fmus[i];
        Py_ssize_t n_in = PyLong_AsSsize_t(PyTuple_GET_ITEM(f, 6));
        Py_ssize_t n_out = PyLong_AsSsize_t(PyTuple_GET_ITEM(f, 9));
        long long ratio = PyLong_AsLongLong(PyTuple_GET_ITEM(f, 12));
        int python = PyObject_IsTrue(PyTuple_GET_ITEM(f, 13));
        Py_ssize_t version;
        if (PyErr_Occurred() || python < 0
            || index_in(f, 10, 2, 4, "an FMU's FMI version", &version) < 0)
            return -1;
        if (n_in < 0 || n_out < 0 || ratio <= 0) {
            PyErr_SetString(PyExc_ValueError, "Stepper: counts must be >= 0 and ratios > 0");
            return -1;
        }
        m->h = PyFloat_AsDouble(PyTuple_GET_ITEM(f, 11));
        if (m->h == -1.0 && PyErr_Occurred())
            return -1;
        m->fmi3 = version == 3;
        if (!(m->component = address(PyTuple_GET_ITEM(f, 0), "component"))
            || !(m->set_real = address(PyTuple_GET_ITEM(f, 1), "the set function"))
            || !(m->do_step = address(PyTuple_GET_ITEM(f, 2), "the step function"))
            || !(m->get_real = address(PyTuple_GET_ITEM(f, 3), "the get function"))
            || !(m->in_vrs = address(PyTuple_GET_ITEM(f, 4), "input value references"))
            || !(m->inputs = address(PyTuple_GET_ITEM(f, 5), "inputs"))
            || !(m->out_vrs = address(PyTuple_GET_ITEM(f, 7), "output value references"))
            || !(m->outputs = address(PyTuple_GET_ITEM(f, 8), "outputs")))
            return -1;
        m->n_in = (size_t)n_in;
        m->n_out = (size_t)n_out;
        m->ratio = ratio;
        m->python = python;
    }
    for (i = 0, c = 0; i < self->n_fmu; i++) {
        PyObject *copies = PyTuple_GET_ITEM(PyTuple_GET_ITEM(fmus, i), 14);
        Fmu *m = &self->fmus[i];
        Py_ssize_t j;
        m->copy0 = c;
        m->n_copy = PyTuple_GET_SIZE(copies);
        m->sets = m->n_copy > 0;
        if (m->sets && m->n_in == 0) {
            PyErr_SetString(PyExc_ValueError, "Stepper: copies into an FMU without inputs");
            return -1;
        }
        for (j = 0; j < m->n_copy; j++, c++) {
            PyObject *t = tuple_of(PyTuple_GET_ITEM(copies, j), 3, "a copy");
            Py_ssize_t src, out, in;
            if (t == NULL || index_in(t, 0, 0, self->n_fmu, "copy source", &src) < 0
                || index_in(t, 1, 0, (Py_ssize_t)self->fmus[src].n_out, "copy output", &out) < 0
                || index_in(t, 2, 0, (Py_ssize_t)m->n_in, "copy input", &in) < 0)
                return -1;
            self->copies[c].src = self->fmus[src].outputs;
            self->copies[c].i = out;
            self->copies[c].j = in;
        }
    }
    for (i = 0; i < self->n_row_copy; i++) {
        PyObject *t = tuple_of(PyTuple_GET_ITEM(row_copies, i), 3, "a row copy");
        Py_ssize_t col, fmu, out;
        if (t == NULL || index_in(t, 0, 1, width, "row copy column", &col) < 0
            || index_in(t, 1, 0, self->n_fmu, "row copy FMU", &fmu) < 0
            || index_in(t, 2, 0, (Py_ssize_t)self->fmus[fmu].n_out, "row copy output", &out) < 0)
            return -1;
        self->row_copies[i].src = self->fmus[fmu].outputs;
        self->row_copies[i].i = out;
        self->row_copies[i].col = col;
    }
    for (i = 0, c = 0; i < self->n_read; i++) {
        PyObject *r = PyTuple_GET_ITEM(reads, i);
        PyObject *positions = PyTuple_GET_ITEM(r, 5);
        Read *d = &self->reads[i];
        Py_ssize_t j, kind;
        if (index_in(r, 0, READ_REAL, READ_BOOLEAN3 + 1, "read kind", &kind) < 0
            || !(d->function = address(PyTuple_GET_ITEM(r, 1), "getter"))
            || !(d->component = address(PyTuple_GET_ITEM(r, 2), "component"))
            || !(d->vrs = address(PyTuple_GET_ITEM(r, 3), "read value references"))
            || !(d->buffer = address(PyTuple_GET_ITEM(r, 4), "read buffer")))
            return -1;
        d->kind = (int)kind;
        d->n = (size_t)PyTuple_GET_SIZE(positions);
        d->pos0 = c;
        for (j = 0; j < (Py_ssize_t)d->n; j++, c++)
            if (index_in(positions, j, 1, width, "read position", &self->positions[c]) < 0)
                return -1;
    }
    Py_INCREF(keep);
    self->keep = keep;
    return 0;
}

static PyObject *stopped(int reason, long long k, Py_ssize_t row, Py_ssize_t which, int call,
                         int status) {
    return Py_BuildValue("(iLnnii)", reason, k, row, which, call, status);
}

/* The FMU's outputs into its output buffer (fmi2GetReal, fmi3GetFloat64): the status. */
static int get_outputs(const Fmu *m) {
    if (m->fmi3)
        return ((fmi3GetFloat64TYPE *)m->get_real)(m->component, m->out_vrs, m->n_out, m->outputs,
                                                   m->n_out);
    return ((fmi2GetRealTYPE *)m->get_real)(m->component, m->out_vrs, m->n_out, m->outputs);
}

/* One FMU's step at time t: hand-over, set, doStep and (read) get; the
 * failing call (CALL_*) and its status, or -1.  fmi3DoStep's results
 * (eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime)
 * go to locals nobody reads: the Python loop ignores them too. */
static int step_fmu(const Stepper *self, const Fmu *m, double t, int read, int *status) {
    Py_ssize_t c;
    for (c = m->copy0; c < m->copy0 + m->n_copy; c++)
        m->inputs[self->copies[c].j] = self->copies[c].src[self->copies[c].i];
    if (m->fmi3) {
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
        fmi3Float64 last = t;
        if (m->sets && (*status = ((fmi3SetFloat64TYPE *)m->set_real)(
                            m->component, m->in_vrs, m->n_in, m->inputs, m->n_in)) > fmi3Warning)
            return CALL_SET;
        if ((*status = ((fmi3DoStepTYPE *)m->do_step)(m->component, t, m->h, fmi3True, &event,
                                                      &terminate, &early, &last)) > fmi3Warning)
            return CALL_STEP;
    } else {
        if (m->sets && (*status = ((fmi2SetRealTYPE *)m->set_real)(
                            m->component, m->in_vrs, m->n_in, m->inputs)) > fmi2Warning)
            return CALL_SET;
        if ((*status = ((fmi2DoStepTYPE *)m->do_step)(m->component, t, m->h, fmi2True)) > fmi2Warning)
            return CALL_STEP;
    }
    if (read && m->n_out && (*status = get_outputs(m)) > fmi2Warning)
        return CALL_GET;
    return -1;
}

/* One sample into row; the failing read's index and its status, or -1. */
static Py_ssize_t sample(const Stepper *self, double *row, double t, int *status) {
    Py_ssize_t i;
    size_t j;
    row[0] = t;
    for (i = 0; i < self->n_row_copy; i++)
        row[self->row_copies[i].col] = self->row_copies[i].src[self->row_copies[i].i];
    for (i = 0; i < self->n_read; i++) {
        const Read *d = &self->reads[i];
        const Py_ssize_t *pos = self->positions + d->pos0;
        if (d->kind == READ_REAL || d->kind == READ_FLOAT64) {
            fmi2Real *b = d->buffer;      /* fmi3Float64 is a double as well */
            *status = d->kind == READ_REAL
                ? ((fmi2GetRealTYPE *)d->function)(d->component, d->vrs, d->n, b)
                : ((fmi3GetFloat64TYPE *)d->function)(d->component, d->vrs, d->n, b, d->n);
            if (*status > fmi2Warning)
                return i;
            for (j = 0; j < d->n; j++)
                row[pos[j]] = b[j];
        } else if (d->kind == READ_BOOLEAN3) {
            fmi3Boolean *b = d->buffer;   /* a C bool each: 1.0 or 0.0, as Python's float() */
            *status = ((fmi3GetBooleanTYPE *)d->function)(d->component, d->vrs, d->n, b, d->n);
            if (*status > fmi2Warning)
                return i;
            for (j = 0; j < d->n; j++)
                row[pos[j]] = b[j] ? 1.0 : 0.0;
        } else {
            fmi2Integer *b = d->buffer;   /* fmi2Boolean and fmi3Int32 are ints as well */
            if (d->kind == READ_INT32)
                *status = ((fmi3GetInt32TYPE *)d->function)(d->component, d->vrs, d->n, b, d->n);
            else if (d->kind == READ_INTEGER)
                *status = ((fmi2GetIntegerTYPE *)d->function)(d->component, d->vrs, d->n, b);
            else
                *status = ((fmi2GetBooleanTYPE *)d->function)(d->component, d->vrs, d->n,
                                                              (fmi2Boolean *)b);
            if (*status > fmi2Warning)
                return i;
            for (j = 0; j < d->n; j++)
                row[pos[j]] = (double)b[j];
        }
    }
    return -1;
}

/* run(k_from, k_to, chunk, row, row_limit) -> (reason, k, row, which, call, status)
 *
 * Ticks k_from .. k_to - 1, rows written into chunk (a writable C-contiguous
 * 2-D float64 buffer of width columns) from row on, at most up to row_limit.
 * reason DONE: k = k_to.  PYTHON_TICK: nothing done at tick k.  SAMPLE: the
 * steps of tick k done, its row not (row = row_limit).  STEP_FAILED: FMU
 * `which` refused call `call` with `status` at tick k.  READ_FAILED: read
 * `which` of the sample after tick k returned `status`. */
static PyObject *Stepper_run(Stepper *self, PyObject *args) {
    long long k_from, k_to, k;
    Py_ssize_t row, row_limit, i, n_due;
    PyObject *chunk, *result = NULL;
    Py_buffer view;
    double *data;
    int status = 0, call;

    if (self->fmus == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Stepper: not initialized");
        return NULL;
    }
    if (!PyArg_ParseTuple(args, "LLOnn", &k_from, &k_to, &chunk, &row, &row_limit))
        return NULL;
    if (PyObject_GetBuffer(chunk, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return NULL;
    if (view.ndim != 2 || view.itemsize != sizeof(double) || view.format == NULL
        || strcmp(view.format, "d") != 0 || view.shape[1] != self->width) {
        PyErr_Format(PyExc_ValueError, "Stepper.run: chunk must be a 2-D float64 array of %zd "
                     "columns", self->width);
        goto out;
    }
    if (k_from < 0 || k_to < k_from || row < 0 || row_limit < row || row_limit > view.shape[0]) {
        PyErr_SetString(PyExc_ValueError, "Stepper.run: need 0 <= k_from <= k_to and "
                        "0 <= row <= row_limit <= rows of chunk");
        goto out;
    }
    data = view.buf;
    for (k = k_from; k < k_to; k++) {
        double t = self->start + (double)k * self->base;
        self->k = k;
        self->row = row;
        if (PyErr_CheckSignals() < 0)
            goto out;
        n_due = 0;
        for (i = 0; i < self->n_fmu; i++) {
            if (k % self->fmus[i].ratio == 0) {
                if (self->fmus[i].python) {
                    result = stopped(PYTHON_TICK, k, row, 0, 0, 0);
                    goto out;
                }
                self->due[n_due++] = i;
            }
        }
        for (i = 0; i < n_due; i++) {
            if ((call = step_fmu(self, &self->fmus[self->due[i]], t, !self->jacobi, &status)) >= 0) {
                if (PyErr_CheckSignals() < 0)   /* Ctrl-C inside the FMU: the interrupt */
                    goto out;
                result = stopped(STEP_FAILED, k, row, self->due[i], call, status);
                goto out;
            }
        }
        if (self->jacobi) {
            for (i = 0; i < n_due; i++) {
                const Fmu *m = &self->fmus[self->due[i]];
                if (m->n_out && (status = get_outputs(m)) > fmi2Warning) {
                    if (PyErr_CheckSignals() < 0)
                        goto out;
                    result = stopped(STEP_FAILED, k, row, self->due[i], CALL_GET, status);
                    goto out;
                }
            }
        }
        if ((k + 1) % self->record_every == 0) {
            Py_ssize_t failed;
            if (row >= row_limit) {
                result = stopped(SAMPLE, k, row, 0, 0, 0);
                goto out;
            }
            failed = sample(self, data + row * self->width,
                            self->start + (double)(k + 1) * self->base, &status);
            if (failed >= 0) {
                if (PyErr_CheckSignals() < 0)
                    goto out;
                result = stopped(READ_FAILED, k, row, failed, 0, status);
                goto out;
            }
            row++;
        }
    }
    self->k = k_to;
    self->row = row;
    result = stopped(DONE, k_to, row, 0, 0, 0);
out:
    PyBuffer_Release(&view);
    return result;
}

static PyMethodDef Stepper_methods[] = {
    {"run", (PyCFunction)Stepper_run, METH_VARARGS,
     "run(k_from, k_to, chunk, row, row_limit) -> (reason, k, row, which, call, status)"},
    {NULL, NULL, 0, NULL}};

static PyMemberDef Stepper_members[] = {
    {"k", T_LONGLONG, offsetof(Stepper, k), READONLY, "the tick run() was at when it stopped"},
    {"row", T_PYSSIZET, offsetof(Stepper, row), READONLY, "the rows filled when run() stopped"},
    {NULL, 0, 0, 0, NULL}};

static PyTypeObject StepperType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "cosim.native._ticks.Stepper",
    .tp_basicsize = sizeof(Stepper),
    .tp_dealloc = (destructor)Stepper_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The master's base ticks over FMI 2.0 and 3.0 function pointers (cosim.master).",
    .tp_methods = Stepper_methods,
    .tp_members = Stepper_members,
    .tp_init = (initproc)Stepper_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef ticks_module = {
    PyModuleDef_HEAD_INIT, "_ticks", "The master's hot loop in C (cosim.master).", -1,
    NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__ticks(void) {
    PyObject *m;
    if (PyType_Ready(&StepperType) < 0)
        return NULL;
    m = PyModule_Create(&ticks_module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&StepperType);
    if (PyModule_AddObject(m, "Stepper", (PyObject *)&StepperType) < 0
        || PyModule_AddIntConstant(m, "DONE", DONE) < 0
        || PyModule_AddIntConstant(m, "PYTHON_TICK", PYTHON_TICK) < 0
        || PyModule_AddIntConstant(m, "SAMPLE", SAMPLE) < 0
        || PyModule_AddIntConstant(m, "STEP_FAILED", STEP_FAILED) < 0
        || PyModule_AddIntConstant(m, "READ_FAILED", READ_FAILED) < 0) {
        Py_DECREF(&StepperType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
