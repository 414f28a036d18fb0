/* fmi2native.c: the core of the flexarm FMUs' native layer, and its FMI 2.0
 * co-simulation entry points (the FMI 3.0 ones, on the same core: fmi3native.c).
 *
 * Generic plumbing, no physics: the calls that need the model go to a Python slave
 * (flexarm_fmi.slave.Slave, through fmi2_python.c); everything else is done here.  The
 * other parts: fmi2_calls.h (which call is allowed in which state), fmi2_states.c (FMU
 * states), fmi2_python.c (the embedded interpreter), fmi2_layer.h (what they share).
 *
 * - Every call checks the state machine against fmi2_calls.h; an illegal call returns
 *   fmi2Error with a message naming the call and the state, and the instance enters
 *   Error.  fmi2Fatal only when a call into the slave fails outside its error handling.
 * - Values live in the slave's numpy buffers; fmi2Get/Set* read and write them here in one
 *   call (type, value reference, causality, variability and range are checked against the
 *   table the slave hands over), without entering Python.  Outputs the slave marked stale
 *   are refreshed by one Python call before they are read, outputs of native steps by
 *   the stepper's observe function.
 * - fmi2DoStep checks h (finite, > 0) and the communication point (the FMU's own time),
 *   and takes the slave's native fast path (NativeStepper, NativeSampler) when it has one.
 *
 * Build-time definitions (set by flexarm_fmi.build):
 *   FLEXARM_GUID, FLEXARM_MODULE, FLEXARM_CLASS, FLEXARM_LIBPYTHON, FLEXARM_PYTHONHOME,
 *   FLEXARM_PYTHONPATH (':'-separated); fmi2_boot.h (the bootstrap, boot.py, as a string).
 * Run-time overrides: FLEXARM_LIBPYTHON, FLEXARM_PYTHONHOME, FLEXARM_PYTHONPATH.
 */
#include "fmi2_layer.h"

/* x as Python's repr(float) writes it: the shortest digits that read back exactly,
 * in exponent form below 1e-4 and from 1e16, else positional with at least one decimal */
const char *repr(double x, char *buf, size_t n) {
    if (isnan(x)) { snprintf(buf, n, "nan"); return buf; }
    if (isinf(x)) { snprintf(buf, n, x > 0 ? "inf" : "-inf"); return buf; }
    int p = 1;
    for (; p < 17; p++) {
        snprintf(buf, n, "%.*e", p - 1, x);
        if (strtod(buf, NULL) == x) break;
    }
    snprintf(buf, n, "%.*e", p - 1, x);
    int e = atoi(strchr(buf, 'e') + 1);
    if (x != 0.0 && (e < -4 || e >= 16)) return buf;
    snprintf(buf, n, "%.*f", p - 1 - e > 0 ? p - 1 - e : 0, x);
    if (!strchr(buf, '.')) strncat(buf, ".0", n - strlen(buf) - 1);
    return buf;
}

const char *state_name(int s) {
    switch (s) {
    case Instantiated: return "Instantiated";
    case InitializationMode: return "InitializationMode";
#if FLEXARM_FMI == 3
    case StepComplete: return "StepMode";
    case StepFailed: return "StepDiscarded";         /* Step Mode after fmi3Discard */
    case EventMode: return "EventMode";
#else
    case StepComplete: return "StepComplete";
    case StepFailed: return "StepFailed";
#endif
    case Terminated: return "Terminated";
    case Error: return "Error";
    default: return "Fatal";
    }
}


static const char *CATEGORIES[] = {"logStatusWarning", "logStatusDiscard",
                                   "logStatusError", "logStatusFatal", "logAll"};
#define N_CATEGORIES 5

/* FMI 2.0's logger treats the message as a format: pass it with '%' escaped (FMI 3.0's
 * takes it as it is). */
void emit(Instance *I, fmi2Status status, const char *category, const char *msg) {
    if (!I || !(I->logger || I->logger3) || I->interrupted) return;
    if (status < fmi2Error) {
        if (!I->logging_on) return;
        int want = 1 << 4;                                  /* logAll */
        if (status == fmi2Warning) want |= 1 << 0;
        if (status == fmi2Discard) want |= 1 << 1;
        if (!(I->categories & want)) return;
    }
    size_t n = strlen(msg), k = 0;
    char *buf = malloc(2 * n + 1);
    if (!buf) return;
    for (size_t i = 0; i < n; i++) {
        if (msg[i] == '%' && !I->logger3) buf[k++] = '%';   /* FMI 3.0's is plain text */
        buf[k++] = msg[i];
    }
    buf[k] = 0;
    if (I->logger3)
        ((void (*)(void *, int, const char *, const char *))I->logger3)(I->env, (int)status,
                                                                          category, buf);
    else
        I->logger(I->env, I->name, status, category, buf);
    free(buf);
}

static const char *category_of(fmi2Status s) {
    switch (s) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

void logf_(Instance *I, fmi2Status status, const char *fmt, ...) {
    char msg[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    emit(I, status, category_of(status), msg);
}

/* called by the Python slave (through ctypes) to log a message */
void flexarm_fmi_log(void *component, int status, const char *category, const char *msg) {
    Instance *I = (Instance *)component;
    emit(I, (fmi2Status)status, category && *category ? category
         : category_of((fmi2Status)status), msg ? msg : "");
}

/* fmi2Error, with a message; the instance enters state Error */
fmi2Status fail(Instance *I, const char *fmt, ...) {
    char msg[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    emit(I, fmi2Error, "logStatusError", msg);
    if (I->state != Fatal) I->state = Error;
    return fmi2Error;
}

/* the state after a call that returned fmi2Error or fmi2Fatal */
fmi2Status errored(Instance *I, fmi2Status s) {
    if (s == fmi2Fatal) I->state = Fatal;
    else if (I->state != Fatal) I->state = Error;
    return s;
}

/* The slave's buffers and table, taken once after it was created (GIL held). */
static int take_layout(Instance *I, char *err, size_t n) {
    static const char *attrs[] = {"_n_vars", "_addr_info", "_addr_range", "_addr_real",
                                  "_addr_integer", "_addr_flags", "_names_blob",
                                  "_n_real", "_n_integer", "_addr_native",
                                  "_addr_was_set", "_addr_sampler", "_addr_dims"};
    PyObject *o[13] = {0};
    int ok = 1;
    for (int i = 0; i < 13 && ok; i++) {
        o[i] = py.GetAttrString(I->slave, attrs[i]);
        if (!o[i]) { fetch_error(err, n); ok = 0; }
    }
    if (ok) {
        I->n_vars = (size_t)py.LongAsLong(o[0]);
        I->info = py.LongAsVoidPtr(o[1]);
        I->range = py.LongAsVoidPtr(o[2]);
        I->real = py.LongAsVoidPtr(o[3]);
        I->integer = py.LongAsVoidPtr(o[4]);
        I->flags = py.LongAsVoidPtr(o[5]);
        I->n_real = (size_t)py.LongAsLong(o[7]);
        I->n_int = (size_t)py.LongAsLong(o[8]);
        I->native = py.LongAsVoidPtr(o[9]);
        I->was_set = py.LongAsVoidPtr(o[10]);
        I->sampler = py.LongAsVoidPtr(o[11]);
        I->dims = py.LongAsVoidPtr(o[12]);
        const char *blob = py.BytesAsString(o[6]);       /* kept alive by the slave */
        if (py.ErrOccurred() || !blob || !I->info || !I->range || !I->flags
            || !I->was_set || !I->dims) {
            snprintf(err, n, "the slave's layout is incomplete");
            py.ErrClear();
            ok = 0;
        } else {
            I->names = calloc(I->n_vars ? I->n_vars : 1, sizeof(char *));
            if (!I->names) { snprintf(err, n, "out of memory"); ok = 0; }
            for (size_t v = 0; ok && v < I->n_vars; v++) {
                I->names[v] = blob;
                blob += strlen(blob) + 1;
            }
        }
    }
    for (int i = 0; i < 13; i++) if (o[i]) py.DecRef(o[i]);
    return ok;
}

/* ------------------------------------------------------------------ URI */
#if FLEXARM_FMI == 2
static int hexval(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* file:///p, file:/p or file://localhost/p (percent-decoded), or a plain path */
static char *uri_to_path(const char *uri) {
    const char *p = uri;
    if (!strncmp(p, "file://localhost/", 17)) p += 16;
    else if (!strncmp(p, "file:///", 8)) p += 7;
    else if (!strncmp(p, "file:/", 6)) p += 5;
    else if (!strncmp(p, "file:", 5)) return NULL;
    size_t n = strlen(p);
    char *out = malloc(n + 1), *q = out;
    if (!out) return NULL;
    for (size_t i = 0; i < n; i++) {
        int h1, h2;
        if (p[i] == '%' && i + 2 <= n && (h1 = hexval(p[i + 1])) >= 0
            && (h2 = hexval(p[i + 2])) >= 0) {
            *q++ = (char)(h1 * 16 + h2);
            i += 2;
        } else {
            *q++ = p[i];
        }
    }
    *q = 0;
    while (q > out + 1 && q[-1] == '/') *--q = 0;     /* no trailing slash */
    return out;
}
#endif

/* ------------------------------------------------------------------ lifecycle */

void free_instance(Instance *I) {
    if (!I) return;
    if (I->slave && py_api && py.IsInitialized()) {
        PyGILState g = py.GILEnsure();
        py.DecRef(I->slave);
        py.GILRelease(g);
    }
    free_states(I);
    free(I->names);
    free(I->name);
    free(I);
}

/* A new instance (no slave yet; the caller sets its logger), or NULL. */
Instance *instance_new(const char *name, int logging_on) {
    Instance *I = calloc(1, sizeof(Instance));
    if (!I) return NULL;
    I->logging_on = logging_on ? 1 : 0;
    I->categories = (1 << N_CATEGORIES) - 1;
    I->state = I->phase = Instantiated;
    I->name = strdup(name ? name : "");
    if (!I->name) { free(I); return NULL; }
    return I;
}

/* The checks of instantiation (name, GUID or instantiation token, resources) and the
 * Python slave: 1, or 0 after logging why (the caller frees the instance). */
int instance_start(Instance *I, const char *call, const char *guid, const char *location) {
    char err[1024];
    char *resources = NULL;
    if (!*I->name) {
        logf_(I, fmi2Error, "%s: the instance name must not be empty", call);
        return 0;
    }
    if (!guid || strcmp(guid, FLEXARM_GUID) != 0) {
        logf_(I, fmi2Error, "%s: %s '%s' does not match this FMU's '%s' "
              "(modelDescription.xml and binary differ)", call,
              FLEXARM_FMI == 3 ? "instantiationToken" : "GUID", guid ? guid : "(null)",
              FLEXARM_GUID);
        return 0;
    }
#if FLEXARM_FMI == 3
    /* FMI 3.0 passes a path (with a trailing separator), not a URI */
    if (location && *location && (resources = strdup(location)) != NULL) {
        size_t n = strlen(resources);
        while (n > 1 && resources[n - 1] == '/') resources[--n] = 0;
    }
#else
    if (location) resources = uri_to_path(location);
#endif
    if (!resources) {
        logf_(I, fmi2Error, "%s: %s '%s' is not a file %s", call,
              FLEXARM_FMI == 3 ? "resourcePath" : "fmuResourceLocation",
              location ? location : "(null)", FLEXARM_FMI == 3 ? "path" : "URI");
        return 0;
    }
    if (!python_ready(err, sizeof err)) {
        logf_(I, fmi2Error, "%s: no Python: %s", call, err);
        free(resources);
        return 0;
    }
    PyGILState g = py.GILEnsure();
    /* FLEXARM_PYTHONPATH (else the recorded build's site-packages) is appended to sys.path
     * only in an interpreter started here: a Python host's sys.path is its own */
    const char *extra = env_or("FLEXARM_PYTHONPATH", FLEXARM_PYTHONPATH);
    I->slave = py.CallMethod(boot_module(), "create", "sssssiKK", resources, FLEXARM_MODULE,
                             FLEXARM_CLASS, I->name, extra, py_started,
                             (unsigned long long)(uintptr_t)&flexarm_fmi_log,
                             (unsigned long long)(uintptr_t)I);
    int ok = I->slave != NULL;
    if (!ok) fetch_error(err, sizeof err);
    else ok = take_layout(I, err, sizeof err);
    py.GILRelease(g);
    if (!ok) {
        logf_(I, fmi2Error, "%s: cannot create the Python slave %s.%s from "
              "'%s': %s", call, FLEXARM_MODULE, FLEXARM_CLASS, resources, err);
        free(resources);
        return 0;
    }
    free(resources);
#if FLEXARM_FMI == 3
    /* the slave's messages name the FMI 3.0 calls */
    if (call_slave(I, "fmi_edition", "i", 3) != fmi2OK) return 0;
#endif
    return 1;
}

#if FLEXARM_FMI == 2
fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    Instance *I = instance_new(instanceName, loggingOn);
    if (!I) return NULL;
    I->logger = functions->logger;
    I->env = functions->componentEnvironment;
    if (instanceName && *instanceName && fmuType != fmi2CoSimulation) {
        logf_(I, fmi2Error, "fmi2Instantiate: %s supports co-simulation only (fmuType = "
              "fmi2CoSimulation)", FLEXARM_CLASS);
        free_instance(I);
        return NULL;
    }
    if (!instance_start(I, "fmi2Instantiate", fmuGUID, fmuResourceLocation)) {
        free_instance(I);
        return NULL;
    }
    return I;
}

void fmi2FreeInstance(fmi2Component c) {
    free_instance((Instance *)c);
}
#endif

/* ------------------------------------------------------------------ the core */
fmi2Status core_set_debug_logging(Instance *I, const char *call, int on, size_t n,
                                  const char *const categories[]) {
    int mask = 0;
    if (n > 0 && !categories)
        return fail(I, "%s: categories is NULL with nCategories = %zu", call, n);
    for (size_t i = 0; i < n; i++) {
        int k = 0;
        while (k < N_CATEGORIES && !(categories[i] && !strcmp(categories[i], CATEGORIES[k])))
            k++;
        if (k == N_CATEGORIES)
            return fail(I, "%s: unknown log category '%s' (known: "
                        "logStatusWarning, logStatusDiscard, logStatusError, "
                        "logStatusFatal, logAll)", call, categories[i] ? categories[i] : "(null)");
        mask |= 1 << k;
    }
    I->logging_on = on ? 1 : 0;
    I->categories = n ? mask : (1 << N_CATEGORIES) - 1;
    return fmi2OK;
}

fmi2Status core_setup(Instance *I, const char *call, double start, int stop_defined,
                      double stop) {
    char b1[40], b2[40];
    if (!isfinite(start))
        return fail(I, "%s: startTime = %s is not finite", call, repr(start, b1, sizeof b1));
    if (stop_defined && !(isfinite(stop) && stop >= start))
        return fail(I, "%s: stopTime = %s must be finite and >= startTime = %s", call,
                    repr(stop, b1, sizeof b1), repr(start, b2, sizeof b2));
    fmi2Status s = call_slave(I, "fmi_setup_experiment", "did", start, stop_defined ? 1 : 0,
                              stop);
    if (s >= fmi2Error) return errored(I, s);
    I->start_time = I->time = start;
    return s;
}

fmi2Status core_enter_initialization(Instance *I) {
    fmi2Status s = call_slave(I, "fmi_enter_initialization_mode", "");
    if (s >= fmi2Error) return errored(I, s);
    I->state = I->phase = InitializationMode;
    I->flags[0] = 1;
    return s;
}

/* state_after: StepComplete, or EventMode (FMI 3.0 with eventModeUsed); the phase (what
 * a state taken now resumes in) is StepComplete either way */
fmi2Status core_exit_initialization(Instance *I, int state_after) {
    fmi2Status s = call_slave(I, "fmi_exit_initialization_mode", "");
    if (s >= fmi2Discard) return errored(I, s == fmi2Discard ? fmi2Error : s);
    I->phase = StepComplete;
    I->state = state_after;
    return s;
}

static void native_outputs(Instance *I);

fmi2Status core_terminate(Instance *I, const char *call) {
    if (I->state != Error && I->flags[1]) native_outputs(I);
    if (I->state != Error && I->flags[0]) {
        /* the getters of Terminated give the final values: compute them now */
        fmi2Status s = call_slave(I, "fmi_refresh", "");
        if (s == fmi2Fatal) return s;
        if (s >= fmi2Error)
            return fail(I, "%s: the final values could not be computed (see "
                        "the message above)", call);
    }
    I->state = Terminated;
    return fmi2OK;
}

fmi2Status core_reset(Instance *I) {
    fmi2Status s = call_slave(I, "fmi_reset", "");
    if (s >= fmi2Error) return errored(I, s);
    I->state = I->phase = Instantiated;
    I->time = I->start_time = 0.0;
    I->clock_active = 0;
    return s;
}

/* ------------------------------------------------------------------ values */
#if FLEXARM_FMI == 3
const char *const TYPE_NAMES[3] = {"Float64", "Int32", "Boolean"};
#else
const char *const TYPE_NAMES[3] = {"Real", "Integer", "Boolean"};
#endif


/* check vr[] against the table for a get or set of type t; NULL-safe */
static fmi2Status check_vrs(Instance *I, const char *call, const fmi2ValueReference vr[],
                            size_t nvr, const void *value, int t) {
    if (nvr == 0) return fmi2OK;
    if (!vr || !value) return fail(I, "%s: vr or value is NULL with nvr = %zu", call, nvr);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= I->n_vars)
            return fail(I, "%s: unknown value reference %u (this FMU has 0..%zu)", call,
                        vr[i], I->n_vars - 1);
        int vt = I->info[3 * vr[i]];
        if (vt != t)
            return fail(I, "%s: %s (value reference %u) is a %s variable, not %s", call,
                        I->names[vr[i]], vr[i], TYPE_NAMES[vt], TYPE_NAMES[t]);
    }
    return fmi2OK;
}

/* The outputs after native steps, from the state buffer by the stepper's observe
 * (NativeStepper): no Python. */
static void native_outputs(Instance *I) {
    const NativeStepper *N = I->native;
    I->flags[1] = 0;
    if (!N || !N->advance || !N->observe) return;
    void (*observe)(const void *, const double *, double *) =
        (void (*)(const void *, const double *, double *))(uintptr_t)N->observe;
    const double *x = (const double *)(uintptr_t)N->x;
    const int32_t *map = (const int32_t *)(uintptr_t)N->map;
    for (int32_t i = 0; i < N->n_map; i++) I->real[map[2 * i]] = x[map[2 * i + 1]];
    observe((const void *)(uintptr_t)N->model, x, I->real + N->obs_offset);
}

static int needs_refresh(Instance *I, const fmi2ValueReference vr[], size_t nvr) {
    if (!(I->flags[0] || I->flags[1]) || I->state == Instantiated) return 0;
    for (size_t i = 0; i < nvr; i++)
        if (I->info[3 * vr[i] + 1] & F_COMPUTED) return 1;
    return 0;
}

static fmi2Status refresh(Instance *I, const char *call, const fmi2ValueReference vr[],
                          size_t nvr) {
    if (!needs_refresh(I, vr, nvr)) return fmi2OK;
    if (I->state == Error || I->state == Terminated) return fmi2OK;   /* as they are */
    if (I->flags[1]) native_outputs(I);
    if (!I->flags[0]) return fmi2OK;
    fmi2Status s = call_slave(I, "fmi_refresh", "");
    if (s == fmi2Fatal) return s;
    if (s >= fmi2Error)
        return fail(I, "%s: the values could not be computed (see the message above)", call);
    return fmi2OK;
}

/* value[i] (double for T_REAL, int32 for T_INTEGER and T_BOOLEAN) of scalar vr[i] */
fmi2Status core_get(Instance *I, const char *call, const fmi2ValueReference vr[], size_t nvr,
                    void *value, int t) {
    if (check_vrs(I, call, vr, nvr, value, t) != fmi2OK) return fmi2Error;
    fmi2Status r = refresh(I, call, vr, nvr);
    if (r != fmi2OK) return r;
    for (size_t i = 0; i < nvr; i++) {
        int off = I->info[3 * vr[i] + 2];
        if (t == T_REAL) ((double *)value)[i] = I->real[off];
        else ((int32_t *)value)[i] = I->integer[off];
    }
    return fmi2OK;
}

/* may variable vr be set in the present state? */
static fmi2Status check_settable(Instance *I, const char *call, fmi2ValueReference v) {
    int f = I->info[3 * v + 1];
    int bit = I->state == Instantiated ? F_SET_INST
            : I->state == InitializationMode ? F_SET_INIT : F_SET_STEP;
    if (f & bit) return fmi2OK;
    if (!(f & (F_SET_INST | F_SET_INIT | F_SET_STEP)))
        return fail(I, "%s: %s (value reference %u) is computed by the FMU and cannot be "
                    "set", call, I->names[v], v);
    return fail(I, "%s: %s (value reference %u) is a fixed parameter: set it before "
                FMI_PREFIX "ExitInitializationMode (the FMU is in state %s)", call,
                I->names[v], v, state_name(I->state));
}

void range_text(Instance *I, fmi2ValueReference v, char *buf, size_t n) {
    int f = I->info[3 * v + 1];
    char lo[40] = "-inf", hi[40] = "inf";
    int integer = I->info[3 * v] == T_INTEGER;
    if (f & F_HAS_MIN) {
        if (integer) snprintf(lo, sizeof lo, "%d", (int)I->range[2 * v]);
        else repr(I->range[2 * v], lo, sizeof lo);
    }
    if (f & F_HAS_MAX) {
        if (integer) snprintf(hi, sizeof hi, "%d", (int)I->range[2 * v + 1]);
        else repr(I->range[2 * v + 1], hi, sizeof hi);
    }
    snprintf(buf, n, "%s%s, %s%s", (f & F_LO_OPEN) || !(f & F_HAS_MIN) ? "(" : "[", lo, hi,
             (f & F_HAS_MAX) ? "]" : ")");
}

int in_range(Instance *I, fmi2ValueReference v, double x) {
    int f = I->info[3 * v + 1];
    if (f & F_HAS_MIN) {
        double lo = I->range[2 * v];
        if ((f & F_LO_OPEN) ? !(x > lo) : !(x >= lo)) return 0;
    }
    if ((f & F_HAS_MAX) && !(x <= I->range[2 * v + 1])) return 0;
    return 1;
}

static void mark_set(Instance *I, const fmi2ValueReference vr[], size_t nvr) {
    for (size_t i = 0; i < nvr; i++) I->was_set[vr[i]] = 1;
    if (nvr && (I->state == Instantiated || I->state == InitializationMode)) I->flags[0] = 1;
}

/* set scalar vr[i] to value[i] (double for T_REAL, int32 for T_INTEGER and T_BOOLEAN):
 * all checked first, then all written */
fmi2Status core_set(Instance *I, const char *call, const fmi2ValueReference vr[], size_t nvr,
                    const void *value, int t) {
    if (check_vrs(I, call, vr, nvr, value, t) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (check_settable(I, call, vr[i]) != fmi2OK) return fmi2Error;
        if (t == T_REAL) {
            double x = ((const double *)value)[i];
            if (!isfinite(x) || !in_range(I, vr[i], x)) {
                char rng[100], xs[40];
                range_text(I, vr[i], rng, sizeof rng);
                return fail(I, "%s: %s = %s is outside the valid range %s", call,
                            I->names[vr[i]], repr(x, xs, sizeof xs), rng);
            }
        } else if (t == T_INTEGER) {
            int32_t x = ((const int32_t *)value)[i];
            if (!in_range(I, vr[i], (double)x)) {
                char rng[100];
                range_text(I, vr[i], rng, sizeof rng);
                return fail(I, "%s: %s = %d is outside the valid range %s", call,
                            I->names[vr[i]], x, rng);
            }
        }
    }
    for (size_t i = 0; i < nvr; i++) {
        int off = I->info[3 * vr[i] + 2];
        if (t == T_REAL) I->real[off] = ((const double *)value)[i];
        else if (t == T_INTEGER) I->integer[off] = ((const int32_t *)value)[i];
        else I->integer[off] = ((const int32_t *)value)[i] ? 1 : 0;
    }
    mark_set(I, vr, nvr);
    return fmi2OK;
}

/* ------------------------------------------------------------------ stepping */
/* ceil(h / h_int) equal substeps with a relative slack of 1e-9, at least 1: the C twin of
 * flexarm.plant.substeps (tests/test_native_step.py holds the two equal). */
static double substeps(double h, double h_int) {
    double n = ceil(h / h_int - 1e-9);
    return n < 1.0 ? 1.0 : n;
}

/* How far t [s] may be from k T_s and count as the sample k: round-off in t, the host's
 * point (relative to t as well, for hosts that sum their steps; at most 1e-3 T_s).
 * CompositeController.step uses the same. */
double core_sample_tol(double T_s, double t) {
    return fmin(1e-9 * fmax(T_s, fabs(t)), 1e-3 * T_s);
}

/* The sampled law's native path (NativeSampler) at every t_k = k T_s in [t, t + h) not
 * yet taken: 1 when it took them all (committed), 0 when the Python step must repeat
 * and report them (nothing changed). */
static int native_samples(Instance *I, double t, double h) {
    const NativeSampler *S = I->sampler;
    if (!(S && S->sample && S->n_state <= 64)) return 0;
    /* the sampled law at every t_k in [t, t + h), as the slave's Python step */
    int (*sample)(const void *, double *, const double *, double *) =
        (int (*)(const void *, double *, const double *, double *))(uintptr_t)S->sample;
    double *state = (double *)(uintptr_t)S->state, copy[64], T_s = S->T_s;
    double tol = core_sample_tol(T_s, t), k = ceil((t - tol) / T_s);
    double k_end = ceil((t + h - tol) / T_s);
    int ok = 1;
    memcpy(copy, state, sizeof(double) * (size_t)S->n_state);
    if (k < copy[0]) k = copy[0];
    /* beyond 2^52 samples k + 1 is no longer exact: the Python step refuses it */
    if (k_end - k > S->max_samples || k_end > 4503599627370496.0) ok = 0;
    copy[0] = k;
    while (ok && copy[0] < k_end)
        ok = sample((const void *)(uintptr_t)S->law, copy, (const double *)(uintptr_t)S->u,
                    (double *)(uintptr_t)S->y) == 0;
    if (ok) memcpy(state, copy, sizeof(double) * (size_t)S->n_state);
    return ok;
}

fmi2Status core_do_step(Instance *I, const char *call, double t, double h) {
    char b1[40], b2[40];
    if (!(isfinite(h) && h > 0.0))
        return fail(I, "%s: communicationStepSize = %s must be finite and > 0", call,
                    repr(h, b1, sizeof b1));
    double tol = 1e-9 * (fabs(I->time) > h ? fabs(I->time) : h);
    if (!isfinite(t) || fabs(t - I->time) > tol)
        return fail(I, "%s: currentCommunicationPoint = %s is not the FMU's time "
                    "%s (steps must follow each other; restore a state to go back)", call,
                    repr(t, b1, sizeof b1), repr(I->time, b2, sizeof b2));
    if (!isfinite(t + h))
        return fail(I, "%s: t + h = %s is not finite", call, repr(t + h, b1, sizeof b1));
    const NativeStepper *N = I->native;
    if (N && N->advance) {
        /* the slave's native stepper on its state buffer: 0 when it took the step (the
         * computed values are then stale); else the state is unchanged and the Python
         * step (the reference) repeats it and reports */
        int (*advance)(const void *, double *, const double *, double, int) =
            (int (*)(const void *, double *, const double *, double, int))(uintptr_t)
            N->advance;
        double n = substeps(h, N->h_int), ug[16];
        const double *u = (const double *)(uintptr_t)N->u;
        if (N->n_u > 0 && N->n_u <= 16) {          /* the inputs, gathered from real */
            const int32_t *um = (const int32_t *)(uintptr_t)N->u_map;
            for (int32_t i = 0; i < N->n_u; i++) ug[i] = I->real[um[i]];
            u = ug;
        }
        if (n <= N->max_substeps && N->n_u <= 16
            && advance((const void *)(uintptr_t)N->model, (double *)(uintptr_t)N->x,
                       u, h / n, (int)n) == 0) {
            if (N->observe) I->flags[1] = 1;      /* computed natively on the next read */
            else I->flags[0] = 1;                 /* by the slave on the next read */
            I->time = t + h;
            return fmi2OK;
        }
    }
    /* the host's point t (within tol of the FMU's time) is the step's start and t + h
     * its end: summing the steps' h instead drifted past the sample tolerance (46 s of
     * 5-ms steps) */
    if (native_samples(I, t, h)) {
        I->time = t + h;
        return fmi2OK;
    }
    fmi2Status s = call_slave(I, "fmi_do_step", "dd", t, h);
    if (s == fmi2OK || s == fmi2Warning) {
        I->time = t + h;
        return s;
    }
    if (s == fmi2Discard) { I->state = StepFailed; return s; }
    return errored(I, s);
}

/* Whether the sampled law has a sample at t not yet taken (FMI 3.0's clock: a step that
 * ends there asks for Event Mode). */
int core_sample_due(Instance *I, double t) {
    const NativeSampler *S = I->sampler;
    if (!(S && S->sample && S->n_state >= 1)) return 0;
    double T_s = S->T_s, k = floor(t / T_s + 0.5);
    if (fabs(t - k * T_s) > core_sample_tol(T_s, t)) return 0;
    return k >= ((const double *)(uintptr_t)S->state)[0];
}

/* FMI 3.0's Event Mode at the FMU's time t: the sample at t (the clock's tick) if it is
 * due, natively or by the Python step over [t, t + 2 tol) (core_sample_tol), which
 * takes the same samples; the time does not move.  fmi2OK also when no sample is due. */
fmi2Status core_sample_at(Instance *I, const char *call) {
    const NativeSampler *S = I->sampler;
    (void)call;
    if (!core_sample_due(I, I->time)) return fmi2OK;
    double h = 2.0 * core_sample_tol(S->T_s, I->time);   /* just past the tick */
    if (native_samples(I, I->time, h)) return fmi2OK;
    fmi2Status s = call_slave(I, "fmi_do_step", "dd", I->time, h);
    if (s == fmi2OK || s == fmi2Warning) return s;
    if (s == fmi2Discard) { I->state = StepFailed; return s; }
    return errored(I, s);
}

/* ------------------------------------------------------------------ FMI 2.0 entry points */
#if FLEXARM_FMI == 2
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2SetDebugLogging);
    return core_set_debug_logging(I, "fmi2SetDebugLogging", loggingOn, nCategories,
                                  categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *I = (Instance *)c;
    (void)toleranceDefined; (void)tolerance;
    ALLOWED(fmi2SetupExperiment);
    return core_setup(I, "fmi2SetupExperiment", startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2EnterInitializationMode);
    return core_enter_initialization(I);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2ExitInitializationMode);
    return core_exit_initialization(I, StepComplete);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2Terminate);
    return core_terminate(I, "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2Reset);
    return core_reset(I);
}

#define GETTER(T, FN, CTYPE) \
fmi2Status FN(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, CTYPE value[]) { \
    Instance *I = (Instance *)c; \
    ALLOWED(FN); \
    return core_get(I, #FN, vr, nvr, value, T); \
}
#define SETTER(T, FN, CTYPE) \
fmi2Status FN(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
              const CTYPE value[]) { \
    Instance *I = (Instance *)c; \
    ALLOWED(FN); \
    return core_set(I, #FN, vr, nvr, value, T); \
}

/* fmi2Real is double, fmi2Integer and fmi2Boolean are int: the core's buffers' types */
GETTER(T_REAL, fmi2GetReal, fmi2Real)
GETTER(T_INTEGER, fmi2GetInteger, fmi2Integer)
GETTER(T_BOOLEAN, fmi2GetBoolean, fmi2Boolean)
SETTER(T_REAL, fmi2SetReal, fmi2Real)
SETTER(T_INTEGER, fmi2SetInteger, fmi2Integer)
SETTER(T_BOOLEAN, fmi2SetBoolean, fmi2Boolean)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2GetString);
    (void)value;
    if (nvr == 0) return fmi2OK;
    return fail(I, "fmi2GetString: this FMU has no String variables (value reference %u)",
                vr ? vr[0] : 0u);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    Instance *I = (Instance *)c;
    (void)value;
    ALLOWED(fmi2SetString);
    if (nvr == 0) return fmi2OK;
    return fail(I, "fmi2SetString: this FMU has no String variables (value reference %u)",
                vr ? vr[0] : 0u);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *I = (Instance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    ALLOWED(fmi2DoStep);
    return core_do_step(I, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
}
fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2CancelStep);
    return fail(I, "fmi2CancelStep: doStep never returns fmi2Pending here; nothing to "
                "cancel");
}


fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2GetStatus);
    (void)s; (void)value;
    return fmi2Discard;                      /* fmi2DoStepStatus: no asynchronous step */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2GetRealStatus);
    if (s != fmi2LastSuccessfulTime || !value) return fmi2Discard;
    *value = I->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2GetIntegerStatus);
    (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2GetBooleanStatus);
    if (s != fmi2Terminated || !value) return fmi2Discard;
    *value = fmi2False;                      /* the FMU never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2GetStringStatus);
    (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    Instance *I = (Instance *)c;
    (void)vr; (void)order; (void)value;
    ALLOWED(fmi2SetRealInputDerivatives);
    if (nvr == 0) return fmi2OK;
    return fail(I, "fmi2SetRealInputDerivatives: canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    Instance *I = (Instance *)c;
    (void)vr; (void)order; (void)value;
    ALLOWED(fmi2GetRealOutputDerivatives);
    if (nvr == 0) return fmi2OK;
    return fail(I, "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    Instance *I = (Instance *)c;
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    ALLOWED(fmi2GetDirectionalDerivative);
    return fail(I, "fmi2GetDirectionalDerivative: providesDirectionalDerivative is false");
}

#endif
