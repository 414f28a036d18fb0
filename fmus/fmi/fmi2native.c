/* fmi2native.c: the native FMI 2.0 co-simulation layer of the flexarm FMUs.
 *
 * Generic plumbing, no physics: it embeds CPython and forwards the calls that need the
 * model to a Python slave (flexarm_fmi.slave.Slave); everything else is done here.
 *
 * - The FMI 2.0 co-simulation state machine (standard, section 4.2.4) is checked on every
 *   call; an illegal call returns fmi2Error with a message naming the call and the state.
 *   After fmi2Error the instance is in state Error: getters (diagnostics), fmi2SetFMUstate,
 *   fmi2Terminate, fmi2Reset and fmi2FreeInstance still work.  fmi2Fatal is returned only
 *   when the embedded interpreter itself fails.
 * - Values live in the slave's numpy buffers; fmi2Get/Set* read and write them here in one
 *   call (type, value reference, causality, variability and range are checked against the
 *   table the slave hands over), without entering Python.  Outputs the slave marked stale
 *   are refreshed by one Python call before they are read.
 * - fmi2DoStep checks h (finite, > 0) and the communication point (the FMU's own time).
 * - FMU states are copies of the buffers plus the slave's internal state; serialized
 *   states carry the FMU's GUID, their size and a checksum.
 * - Python: the interpreter of the process is used when there is one; otherwise the
 *   libpython recorded at build time is loaded (RTLD_GLOBAL) and initialized.  An
 *   interpreter started here is never finalized, and nothing runs at process exit.  Every
 *   Python call takes the GIL, so calls may come from any host thread.  No Python symbol is
 *   linked: all are looked up at run time.
 *
 * Build-time definitions (set by flexarm_fmi.build):
 *   FLEXARM_GUID, FLEXARM_MODULE, FLEXARM_CLASS, FLEXARM_LIBPYTHON, FLEXARM_PYTHONHOME,
 *   FLEXARM_PYTHONPATH (':'-separated).
 * Run-time overrides: FLEXARM_LIBPYTHON, FLEXARM_PYTHONHOME, FLEXARM_PYTHONPATH.
 */
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>

#include "fmi2Functions.h"

#ifndef FLEXARM_GUID
#error FLEXARM_GUID must be defined
#endif

/* ------------------------------------------------------------------ Python C API */
typedef struct _object PyObject;
typedef int PyGILState;

static struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void *(*EvalSaveThread)(void);
    PyGILState (*GILEnsure)(void);
    void (*GILRelease)(PyGILState);
    void (*SetPythonHome)(const wchar_t *);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    PyObject *(*CompileString)(const char *, const char *, int);
    PyObject *(*ExecCodeModule)(const char *, PyObject *);
    PyObject *(*GetModuleDict)(void);
    PyObject *(*DictGetItemString)(PyObject *, const char *);
    PyObject *(*CallMethod)(PyObject *, const char *, const char *, ...);
    PyObject *(*GetAttrString)(PyObject *, const char *);
    long (*LongAsLong)(PyObject *);
    void *(*LongAsVoidPtr)(PyObject *);
    char *(*BytesAsString)(PyObject *);
    ssize_t (*BytesSize)(PyObject *);
    PyObject *(*BytesFromStringAndSize)(const char *, ssize_t);
    PyObject *(*ErrOccurred)(void);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrNormalize)(PyObject **, PyObject **, PyObject **);
    void (*ErrClear)(void);
    PyObject *(*ObjectStr)(PyObject *);
    const char *(*UnicodeAsUTF8)(PyObject *);
    void (*DecRef)(PyObject *);
} py;

#define Py_file_input 257

static pthread_mutex_t py_lock = PTHREAD_MUTEX_INITIALIZER;
static int py_ready = 0;            /* API resolved and interpreter initialized */
static int py_started = 0;          /* the interpreter was started here (a C host) */
static char py_error[1024];         /* why it could not be made ready */
static PyObject *boot = NULL;       /* the bootstrap module (borrowed from sys.modules) */

/* The bootstrap: imports the slave's module from the FMU's resources folder, with that
 * folder on sys.path only while importing (no sys.path growth), and creates a slave.
 * The module and the packages it imports carry the build's source tag in their names
 * (flexarm_fmi.build.vendored): never the host's flexarm, nor another build's.
 * extra_path is appended to sys.path: $FLEXARM_PYTHONPATH when set, else the build's
 * site-packages in an interpreter started here only (a Python host's sys.path is left
 * as it is). */
static const char BOOT_SRC[] =
    "import importlib, sys\n"
    "def create(resources, module, cls, name, extra_path, build_path, log_address,\n"
    "           component):\n"
    "    for p in extra_path.split(':') if extra_path else ():\n"
    "        if p and p not in sys.path:\n"
    "            sys.path.append(p)\n"
    "    mod = sys.modules.get(module)\n"
    "    if mod is None:\n"
    "        sys.path.insert(0, resources)\n"
    "        try:\n"
    "            mod = importlib.import_module(module)\n"
    "        except ModuleNotFoundError as exc:\n"
    "            top = (exc.name or '').split('.')[0]\n"
    "            if top not in ('numpy', 'scipy'):\n"
    "                raise\n"
    "            raise ImportError(f'{top} is not importable in this Python '\n"
    "                              f'({sys.executable}, {sys.version.split()[0]}): install '\n"
    "                              f'{top} into its environment, or put a site-packages that '\n"
    "                              f'has it on PYTHONPATH (the build used {build_path})'\n"
    "                              ) from None\n"
    "        finally:\n"
    "            try:\n"
    "                sys.path.remove(resources)\n"
    "            except ValueError:\n"
    "                pass\n"
    "    return getattr(mod, cls)(name, resources, log_address, component)\n";

/* one bootstrap per build (FLEXARM_MODULE carries the build's source tag) */
#define BOOT_NAME "_flexarm_fmi_boot_" FLEXARM_MODULE

static int resolve(void *lib) {
#define SYM(field, name) \
    if (!(*(void **)&py.field = dlsym(lib, name))) { \
        snprintf(py_error, sizeof py_error, "symbol %s not found in libpython", name); \
        return 0; }
    SYM(IsInitialized, "Py_IsInitialized")
    SYM(InitializeEx, "Py_InitializeEx")
    SYM(EvalSaveThread, "PyEval_SaveThread")
    SYM(GILEnsure, "PyGILState_Ensure")
    SYM(GILRelease, "PyGILState_Release")
    SYM(DecodeLocale, "Py_DecodeLocale")
    SYM(CompileString, "Py_CompileString")
    SYM(ExecCodeModule, "PyImport_ExecCodeModule")
    SYM(GetModuleDict, "PyImport_GetModuleDict")
    SYM(DictGetItemString, "PyDict_GetItemString")
    SYM(CallMethod, "PyObject_CallMethod")
    SYM(GetAttrString, "PyObject_GetAttrString")
    SYM(LongAsLong, "PyLong_AsLong")
    SYM(LongAsVoidPtr, "PyLong_AsVoidPtr")
    SYM(BytesAsString, "PyBytes_AsString")
    SYM(BytesSize, "PyBytes_Size")
    SYM(BytesFromStringAndSize, "PyBytes_FromStringAndSize")
    SYM(ErrOccurred, "PyErr_Occurred")
    SYM(ErrFetch, "PyErr_Fetch")
    SYM(ErrNormalize, "PyErr_NormalizeException")
    SYM(ErrClear, "PyErr_Clear")
    SYM(ObjectStr, "PyObject_Str")
    SYM(UnicodeAsUTF8, "PyUnicode_AsUTF8")
    SYM(DecRef, "Py_DecRef")
#undef SYM
    *(void **)&py.SetPythonHome = dlsym(lib, "Py_SetPythonHome");   /* optional */
    return 1;
}

static const char *env_or(const char *name, const char *fallback) {
    const char *v = getenv(name);
    return (v && *v) ? v : fallback;
}

/* The text of the pending Python exception (cleared), into buf. */
static void fetch_error(char *buf, size_t n) {
    PyObject *t = NULL, *v = NULL, *tb = NULL, *s;
    const char *text = NULL;
    if (!py.ErrOccurred()) { snprintf(buf, n, "unknown Python error"); return; }
    py.ErrFetch(&t, &v, &tb);
    py.ErrNormalize(&t, &v, &tb);
    s = v ? py.ObjectStr(v) : NULL;
    if (s) text = py.UnicodeAsUTF8(s);
    snprintf(buf, n, "%s", text ? text : "unprintable Python exception");
    if (!text) py.ErrClear();
    if (s) py.DecRef(s);
    if (t) py.DecRef(t);
    if (v) py.DecRef(v);
    if (tb) py.DecRef(tb);
}

/* Make the API and an interpreter available; 1 on success, else 0 with py_error. */
static int python_ready(void) {
    pthread_mutex_lock(&py_lock);
    if (py_ready) { pthread_mutex_unlock(&py_lock); return 1; }
    if (py_error[0]) { pthread_mutex_unlock(&py_lock); return 0; }
    /* a Python already in the process (a Python host, or an executable that contains
     * Python statically): use it, never load a second libpython */
    void *lib = RTLD_DEFAULT;
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        const char *path = env_or("FLEXARM_LIBPYTHON", FLEXARM_LIBPYTHON);
        lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
        if (!lib) {
            snprintf(py_error, sizeof py_error, "cannot load libpython '%s' (%s); set "
                     "FLEXARM_LIBPYTHON to the path of a libpython3.x.so", path, dlerror());
            pthread_mutex_unlock(&py_lock);
            return 0;
        }
    }
    if (!resolve(lib)) { pthread_mutex_unlock(&py_lock); return 0; }
    if (!py.IsInitialized()) {
        /* started here: the home is the one recorded at build time unless overridden */
        const char *home = getenv("FLEXARM_PYTHONHOME");
        if (!(home && *home) && !getenv("PYTHONHOME")) home = FLEXARM_PYTHONHOME;
        if (home && *home) {
            wchar_t *w = py.DecodeLocale(home, NULL);   /* kept: Python keeps the pointer */
            if (w && py.SetPythonHome) py.SetPythonHome(w);
            else if (!getenv("PYTHONHOME")) setenv("PYTHONHOME", home, 0);
        }
        /* UTF-8 mode: file names are UTF-8 whatever the host's locale (a C host often
         * runs under the C locale, where Python would use ASCII) */
        int *utf8 = (int *)dlsym(lib, "Py_UTF8Mode");
        if (utf8) *utf8 = 1;
        else setenv("PYTHONUTF8", "1", 0);
        py.InitializeEx(0);                            /* no signal handlers */
        py_started = 1;
        py.EvalSaveThread();                           /* release the GIL; never finalized */
    }
    PyGILState g = py.GILEnsure();
    PyObject *mods = py.GetModuleDict();
    boot = py.DictGetItemString(mods, BOOT_NAME);
    if (!boot) {
        PyObject *code = py.CompileString(BOOT_SRC, "<" BOOT_NAME ">", Py_file_input);
        PyObject *m = code ? py.ExecCodeModule(BOOT_NAME, code) : NULL;
        if (code) py.DecRef(code);
        if (!m) {
            char msg[800];
            fetch_error(msg, sizeof msg);
            snprintf(py_error, sizeof py_error, "bootstrap failed: %s", msg);
        } else {
            py.DecRef(m);                              /* sys.modules keeps it */
            boot = py.DictGetItemString(mods, BOOT_NAME);
        }
    }
    py.GILRelease(g);
    py_ready = boot != NULL;
    pthread_mutex_unlock(&py_lock);
    return py_ready;
}

/* x as Python's repr(float) writes it: the shortest digits that read back exactly,
 * in exponent form below 1e-4 and from 1e16, else positional with at least one decimal */
static const char *repr(double x, char *buf, size_t n) {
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

/* ------------------------------------------------------------------ instance */
typedef enum {
    Instantiated = 1 << 0, InitializationMode = 1 << 1, StepComplete = 1 << 2,
    StepFailed = 1 << 3, Terminated = 1 << 4, Error = 1 << 5, Fatal = 1 << 6
} State;

static const char *state_name(int s) {
    switch (s) {
    case Instantiated: return "Instantiated";
    case InitializationMode: return "InitializationMode";
    case StepComplete: return "StepComplete";
    case StepFailed: return "StepFailed";
    case Terminated: return "Terminated";
    case Error: return "Error";
    default: return "Fatal";
    }
}

/* A slave's native stepper (flexarm_fmi.slave.NativeStepper): fmi2DoStep advances the
 * state buffer x with the inputs u held by advance(model, x, u, h / n, n), n =
 * substeps(h, h_int) <= max_substeps; advance returns 0, or non-zero with x unchanged.
 * The outputs are then marked stale: computed natively (observe) on the next read, or
 * by the slave. */
typedef struct {
    uint64_t advance, model, x, u;
    double h_int, max_substeps;
    /* optional: after a step, real[map[2 i]] = x[map[2 i + 1]] for i < n_map (int32
     * pairs) and observe(model, x, real + obs_offset); observe 0: the computed values are
     * marked stale instead, for the slave to compute on the next read */
    uint64_t observe, map;
    int32_t n_map, obs_offset;
    /* optional: n_u > 0 (at most 16): advance gets u[i] = real[u_map[i]] (int32 offsets:
     * inputs that are not adjacent in real) instead of the buffer u */
    uint64_t u_map;
    int32_t n_u, reserved;
} NativeStepper;

/* A sampled slave's native law (flexarm_fmi.slave.NativeSampler): fmi2DoStep takes every
 * sample t_k = k T_s in [t, t + h) by sample(law, state, u, y) on a copy of the state
 * (state[0] = k, n_state values), with the inputs u as set, the outputs written to y,
 * and commits the copy at the end; sample returns 0, or non-zero with the copy and y
 * unchanged, and then the Python step repeats the whole step and reports. */
typedef struct {
    uint64_t sample, law, state, u, y;
    double T_s, max_samples, n_state;
} NativeSampler;

/* variable table, as handed over by the slave: info[vr] = {type, flags, offset} */
enum { T_REAL = 0, T_INTEGER = 1, T_BOOLEAN = 2 };
enum {
    F_SET_INST = 1, F_SET_INIT = 2, F_SET_STEP = 4, F_LO_OPEN = 8, F_HAS_MIN = 16,
    F_HAS_MAX = 32, F_COMPUTED = 64
};

typedef struct StateBlob StateBlob;
struct StateBlob {
    uint64_t magic;
    StateBlob *next;
    double time;
    size_t n_extra;
    double *real;
    int32_t *integer;
    char *extra;
};
#define STATE_MAGIC 0x464c584153544154ULL   /* "FLXASTAT" */

typedef struct {
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    int logging_on;
    int categories;               /* bit mask over CATEGORIES */
    int state;
    double time, start_time;
    PyObject *slave;
    size_t n_vars, n_real, n_int;
    const int32_t *info;          /* n_vars x 3 */
    const double *range;          /* n_vars x 2 */
    const char **names;
    double *real;
    int32_t *integer;
    int32_t *flags;               /* [0]: computed values stale (the slave computes them),
                                     [1]: outputs stale after native steps (observe) */
    const NativeStepper *native;  /* doStep's fast path (advance 0: none) */
    const NativeSampler *sampler; /* or this one (sample 0: none) */
    uint8_t *was_set;             /* [vr]: set by the host since instantiation or reset */
    StateBlob *states;
} Instance;

static const char *CATEGORIES[] = {"logStatusWarning", "logStatusDiscard",
                                   "logStatusError", "logStatusFatal", "logAll"};
#define N_CATEGORIES 5

/* The host logger treats the message as a format: pass it with '%' escaped. */
static void emit(Instance *I, fmi2Status status, const char *category, const char *msg) {
    if (!I || !I->logger) return;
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
        if (msg[i] == '%') buf[k++] = '%';
        buf[k++] = msg[i];
    }
    buf[k] = 0;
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

static void logf_(Instance *I, fmi2Status status, const char *fmt, ...) {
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
static fmi2Status fail(Instance *I, const char *fmt, ...) {
    char msg[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    emit(I, fmi2Error, "logStatusError", msg);
    if (I->state != Fatal) I->state = Error;
    return fmi2Error;
}

#define ALLOWED(call, mask) do { \
    if (!c) return fmi2Error; \
    if (I->state == Fatal) return fmi2Fatal; \
    if (!(I->state & (mask))) \
        return fail(I, "%s is not allowed in state %s", call, state_name(I->state)); \
} while (0)

/* Call a slave method returning a status int; the GIL is taken here.  A Python-level
 * failure of the call itself (the slave never raises) is a real internal failure. */
static fmi2Status call_slave(Instance *I, const char *method, const char *fmt, ...) {
    /* only the argument patterns used below: "", "dd", "did" */
    PyGILState g = py.GILEnsure();
    PyObject *r;
    va_list ap;
    va_start(ap, fmt);
    if (!strcmp(fmt, "dd")) {
        double a = va_arg(ap, double), b = va_arg(ap, double);
        r = py.CallMethod(I->slave, method, "dd", a, b);
    } else if (!strcmp(fmt, "did")) {
        double a = va_arg(ap, double);
        int b = va_arg(ap, int);
        double d = va_arg(ap, double);
        r = py.CallMethod(I->slave, method, "did", a, b, d);
    } else {
        r = py.CallMethod(I->slave, method, NULL);
    }
    va_end(ap);
    long s = 3;
    if (r) {
        s = py.LongAsLong(r);
        py.DecRef(r);
        if (s == -1 && py.ErrOccurred()) r = NULL;
    }
    if (!r) {
        char msg[1024];
        fetch_error(msg, sizeof msg);
        py.GILRelease(g);
        logf_(I, fmi2Error, "%s: internal error in the Python slave: %s", method, msg);
        return fmi2Error;
    }
    py.GILRelease(g);
    return (s >= 0 && s <= 3) ? (fmi2Status)s : fmi2Error;
}

/* The slave's buffers and table, taken once after it was created (GIL held). */
static int take_layout(Instance *I, char *err, size_t n) {
    static const char *attrs[] = {"_n_vars", "_addr_info", "_addr_range", "_addr_real",
                                  "_addr_integer", "_addr_flags", "_names_blob",
                                  "_n_real", "_n_integer", "_addr_native",
                                  "_addr_was_set", "_addr_sampler"};
    PyObject *o[12] = {0};
    int ok = 1;
    for (int i = 0; i < 12 && ok; i++) {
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
        const char *blob = py.BytesAsString(o[6]);       /* kept alive by the slave */
        if (py.ErrOccurred() || !blob || !I->info || !I->range || !I->flags
            || !I->was_set) {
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
    for (int i = 0; i < 12; i++) if (o[i]) py.DecRef(o[i]);
    return ok;
}

/* ------------------------------------------------------------------ URI */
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

/* ------------------------------------------------------------------ lifecycle */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void free_states(Instance *I) {
    StateBlob *s = I->states;
    while (s) {
        StateBlob *next = s->next;
        s->magic = 0;
        free(s->real); free(s->integer); free(s->extra); free(s);
        s = next;
    }
    I->states = NULL;
}

static void free_instance(Instance *I) {
    if (!I) return;
    if (I->slave && py_ready && py.IsInitialized()) {
        PyGILState g = py.GILEnsure();
        py.DecRef(I->slave);
        py.GILRelease(g);
    }
    free_states(I);
    free(I->names);
    free(I->name);
    free(I);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    Instance *I = calloc(1, sizeof(Instance));
    if (!I) return NULL;
    I->logger = functions->logger;
    I->env = functions->componentEnvironment;
    I->logging_on = loggingOn ? 1 : 0;
    I->categories = (1 << N_CATEGORIES) - 1;
    I->state = Instantiated;
    I->name = strdup(instanceName ? instanceName : "");
    if (!I->name) { free(I); return NULL; }
    char err[1024];
    char *resources = NULL;
    if (!instanceName || !*instanceName) {
        logf_(I, fmi2Error, "fmi2Instantiate: the instance name must not be empty");
        goto fail;
    }
    if (fmuType != fmi2CoSimulation) {
        logf_(I, fmi2Error, "fmi2Instantiate: %s supports co-simulation only (fmuType = "
              "fmi2CoSimulation)", FLEXARM_CLASS);
        goto fail;
    }
    if (!fmuGUID || strcmp(fmuGUID, FLEXARM_GUID) != 0) {
        logf_(I, fmi2Error, "fmi2Instantiate: GUID '%s' does not match this FMU's '%s' "
              "(modelDescription.xml and binary differ)", fmuGUID ? fmuGUID : "(null)",
              FLEXARM_GUID);
        goto fail;
    }
    if (!fmuResourceLocation || !(resources = uri_to_path(fmuResourceLocation))) {
        logf_(I, fmi2Error, "fmi2Instantiate: fmuResourceLocation '%s' is not a file URI",
              fmuResourceLocation ? fmuResourceLocation : "(null)");
        goto fail;
    }
    if (!python_ready()) {
        logf_(I, fmi2Error, "fmi2Instantiate: no Python: %s", py_error);
        goto fail;
    }
    PyGILState g = py.GILEnsure();
    /* an explicit FLEXARM_PYTHONPATH is always appended; the recorded build's only to an
     * interpreter started here (a Python host's sys.path is its own) */
    const char *extra = getenv("FLEXARM_PYTHONPATH");
    if (!(extra && *extra)) extra = py_started ? FLEXARM_PYTHONPATH : "";
    I->slave = py.CallMethod(boot, "create", "ssssssKK", resources, FLEXARM_MODULE,
                             FLEXARM_CLASS, I->name, extra, FLEXARM_PYTHONPATH,
                             (unsigned long long)(uintptr_t)&flexarm_fmi_log,
                             (unsigned long long)(uintptr_t)I);
    int ok = I->slave != NULL;
    if (!ok) fetch_error(err, sizeof err);
    else ok = take_layout(I, err, sizeof err);
    py.GILRelease(g);
    if (!ok) {
        logf_(I, fmi2Error, "fmi2Instantiate: cannot create the Python slave %s.%s from "
              "'%s': %s", FLEXARM_MODULE, FLEXARM_CLASS, resources, err);
        goto fail;
    }
    free(resources);
    return I;
fail:
    free(resources);
    free_instance(I);
    return NULL;
}

void fmi2FreeInstance(fmi2Component c) {
    free_instance((Instance *)c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2SetDebugLogging", ~0);
    int mask = 0;
    if (nCategories > 0 && !categories)
        return fail(I, "fmi2SetDebugLogging: categories is NULL with nCategories = %zu",
                    nCategories);
    for (size_t i = 0; i < nCategories; i++) {
        int k = 0;
        while (k < N_CATEGORIES && !(categories[i] && !strcmp(categories[i], CATEGORIES[k])))
            k++;
        if (k == N_CATEGORIES)
            return fail(I, "fmi2SetDebugLogging: unknown log category '%s' (known: "
                        "logStatusWarning, logStatusDiscard, logStatusError, "
                        "logStatusFatal, logAll)", categories[i] ? categories[i] : "(null)");
        mask |= 1 << k;
    }
    I->logging_on = loggingOn ? 1 : 0;
    I->categories = nCategories ? mask : (1 << N_CATEGORIES) - 1;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *I = (Instance *)c;
    char b1[40], b2[40];
    (void)toleranceDefined; (void)tolerance;
    ALLOWED("fmi2SetupExperiment", Instantiated);
    if (!isfinite(startTime))
        return fail(I, "fmi2SetupExperiment: startTime = %s is not finite",
                    repr(startTime, b1, sizeof b1));
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return fail(I, "fmi2SetupExperiment: stopTime = %s must be finite and >= startTime "
                    "= %s", repr(stopTime, b1, sizeof b1), repr(startTime, b2, sizeof b2));
    fmi2Status s = call_slave(I, "fmi_setup_experiment", "did", startTime,
                              stopTimeDefined ? 1 : 0, stopTime);
    if (s == fmi2Error) { I->state = Error; return s; }
    I->start_time = I->time = startTime;
    return s;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2EnterInitializationMode", Instantiated);
    fmi2Status s = call_slave(I, "fmi_enter_initialization_mode", "");
    if (s == fmi2Error) { I->state = Error; return s; }
    I->state = InitializationMode;
    I->flags[0] = 1;
    return s;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2ExitInitializationMode", InitializationMode);
    fmi2Status s = call_slave(I, "fmi_exit_initialization_mode", "");
    if (s >= fmi2Discard) { I->state = Error; return fmi2Error; }
    I->state = StepComplete;
    return s;
}

static void native_outputs(Instance *I);

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2Terminate", StepComplete | StepFailed | Error);
    if (I->state != Error && I->flags[1]) native_outputs(I);
    if (I->state != Error && I->flags[0]) {
        /* the getters of Terminated give the final values: compute them now */
        fmi2Status s = call_slave(I, "fmi_refresh", "");
        if (s >= fmi2Error)
            return fail(I, "fmi2Terminate: the final values could not be computed (see "
                        "the message above)");
    }
    I->state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2Reset", ~0);
    fmi2Status s = call_slave(I, "fmi_reset", "");
    if (s == fmi2Error) { I->state = Error; return s; }
    I->state = Instantiated;
    I->time = I->start_time = 0.0;
    return s;
}

/* ------------------------------------------------------------------ values */
static const char *TYPE_NAMES[] = {"Real", "Integer", "Boolean"};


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
    if (s >= fmi2Error)
        return fail(I, "%s: the values could not be computed (see the message above)", call);
    return fmi2OK;
}

#define GETTER(T, FN, CTYPE, STORE) \
fmi2Status FN(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, CTYPE value[]) { \
    Instance *I = (Instance *)c; \
    ALLOWED(#FN, InitializationMode | StepComplete | StepFailed | Terminated | Error); \
    if (check_vrs(I, #FN, vr, nvr, value, T) != fmi2OK) return fmi2Error; \
    if (refresh(I, #FN, vr, nvr) != fmi2OK) return fmi2Error; \
    for (size_t i = 0; i < nvr; i++) value[i] = (CTYPE)I->STORE[I->info[3 * vr[i] + 2]]; \
    return fmi2OK; \
}

GETTER(T_REAL, fmi2GetReal, fmi2Real, real)
GETTER(T_INTEGER, fmi2GetInteger, fmi2Integer, integer)
GETTER(T_BOOLEAN, fmi2GetBoolean, fmi2Boolean, integer)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2GetString", InitializationMode | StepComplete | StepFailed | Terminated
            | Error);
    if (nvr == 0) return fmi2OK;
    return fail(I, "fmi2GetString: this FMU has no String variables (value reference %u)",
                vr ? vr[0] : 0u);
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
                "fmi2ExitInitializationMode (the FMU is in state %s)", call, I->names[v], v,
                state_name(I->state));
}

static void range_text(Instance *I, fmi2ValueReference v, char *buf, size_t n) {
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

static int in_range(Instance *I, fmi2ValueReference v, double x) {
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

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2SetReal", Instantiated | InitializationMode | StepComplete);
    if (check_vrs(I, "fmi2SetReal", vr, nvr, value, T_REAL) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (check_settable(I, "fmi2SetReal", vr[i]) != fmi2OK) return fmi2Error;
        if (!isfinite(value[i]) || !in_range(I, vr[i], value[i])) {
            char rng[100], x[40];
            range_text(I, vr[i], rng, sizeof rng);
            return fail(I, "fmi2SetReal: %s = %s is outside the valid range %s",
                        I->names[vr[i]], repr(value[i], x, sizeof x), rng);
        }
    }
    for (size_t i = 0; i < nvr; i++) I->real[I->info[3 * vr[i] + 2]] = value[i];
    mark_set(I, vr, nvr);
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2SetInteger", Instantiated | InitializationMode | StepComplete);
    if (check_vrs(I, "fmi2SetInteger", vr, nvr, value, T_INTEGER) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (check_settable(I, "fmi2SetInteger", vr[i]) != fmi2OK) return fmi2Error;
        if (!in_range(I, vr[i], (double)value[i])) {
            char rng[100];
            range_text(I, vr[i], rng, sizeof rng);
            return fail(I, "fmi2SetInteger: %s = %d is outside the valid range %s",
                        I->names[vr[i]], value[i], rng);
        }
    }
    for (size_t i = 0; i < nvr; i++) I->integer[I->info[3 * vr[i] + 2]] = value[i];
    mark_set(I, vr, nvr);
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2SetBoolean", Instantiated | InitializationMode | StepComplete);
    if (check_vrs(I, "fmi2SetBoolean", vr, nvr, value, T_BOOLEAN) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        if (check_settable(I, "fmi2SetBoolean", vr[i]) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) I->integer[I->info[3 * vr[i] + 2]] = value[i] ? 1 : 0;
    mark_set(I, vr, nvr);
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    Instance *I = (Instance *)c;
    (void)value;
    ALLOWED("fmi2SetString", Instantiated | InitializationMode | StepComplete);
    if (nvr == 0) return fmi2OK;
    return fail(I, "fmi2SetString: this FMU has no String variables (value reference %u)",
                vr ? vr[0] : 0u);
}

/* ------------------------------------------------------------------ stepping */
/* ceil(h / h_int) equal substeps with a relative slack of 1e-9, at least 1: the C twin of
 * flexarm.plant.substeps (tests/test_native_step.py holds the two equal). */
static double substeps(double h, double h_int) {
    double n = ceil(h / h_int - 1e-9);
    return n < 1.0 ? 1.0 : n;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *I = (Instance *)c;
    double t = currentCommunicationPoint, h = communicationStepSize;
    char b1[40], b2[40];
    (void)noSetFMUStatePriorToCurrentPoint;
    ALLOWED("fmi2DoStep", StepComplete);
    if (!(isfinite(h) && h > 0.0))
        return fail(I, "fmi2DoStep: communicationStepSize = %s must be finite and > 0",
                    repr(h, b1, sizeof b1));
    double tol = 1e-9 * (fabs(I->time) > h ? fabs(I->time) : h);
    if (!isfinite(t) || fabs(t - I->time) > tol)
        return fail(I, "fmi2DoStep: currentCommunicationPoint = %s is not the FMU's time "
                    "%s (steps must follow each other; restore a state to go back)",
                    repr(t, b1, sizeof b1), repr(I->time, b2, sizeof b2));
    if (!isfinite(t + h))
        return fail(I, "fmi2DoStep: t + h = %s is not finite", repr(t + h, b1, sizeof b1));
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
            I->time = I->time + h;
            return fmi2OK;
        }
    }
    const NativeSampler *S = I->sampler;
    if (S && S->sample && S->n_state <= 64) {
        /* the sampled law at every t_k in [t, t + h), as the slave's Python step */
        int (*sample)(const void *, double *, const double *, double *) =
            (int (*)(const void *, double *, const double *, double *))(uintptr_t)S->sample;
        double *state = (double *)(uintptr_t)S->state, copy[64], T_s = S->T_s;
        double tol = 1e-9 * T_s, k = ceil((I->time - tol) / T_s);
        double k_end = ceil((I->time + h - tol) / T_s);
        int ok = 1;
        memcpy(copy, state, sizeof(double) * (size_t)S->n_state);
        if (k < copy[0]) k = copy[0];
        /* beyond 2^52 samples k + 1 is no longer exact: the Python step refuses it */
        if (k_end - k > S->max_samples || k_end > 4503599627370496.0) ok = 0;
        copy[0] = k;
        while (ok && copy[0] < k_end)
            ok = sample((const void *)(uintptr_t)S->law, copy, (const double *)(uintptr_t)S->u,
                        (double *)(uintptr_t)S->y) == 0;
        if (ok) {
            memcpy(state, copy, sizeof(double) * (size_t)S->n_state);
            I->time = I->time + h;
            return fmi2OK;
        }
    }
    fmi2Status s = call_slave(I, "fmi_do_step", "dd", I->time, h);
    if (s == fmi2OK || s == fmi2Warning) {
        I->time = I->time + h;
        return s;
    }
    if (s == fmi2Discard) { I->state = StepFailed; return s; }
    I->state = Error;
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2CancelStep", ~0);
    return fail(I, "fmi2CancelStep: doStep never returns fmi2Pending here; nothing to "
                "cancel");
}

#define STATUS_MASK (StepComplete | StepFailed | Terminated)

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2GetStatus", STATUS_MASK);
    (void)s; (void)value;
    return fmi2Discard;                      /* fmi2DoStepStatus: no asynchronous step */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2GetRealStatus", STATUS_MASK);
    if (s != fmi2LastSuccessfulTime || !value) return fmi2Discard;
    *value = I->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2GetIntegerStatus", STATUS_MASK);
    (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2GetBooleanStatus", STATUS_MASK);
    if (s != fmi2Terminated || !value) return fmi2Discard;
    *value = fmi2False;                      /* the FMU never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2GetStringStatus", STATUS_MASK);
    (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    Instance *I = (Instance *)c;
    (void)vr; (void)order; (void)value;
    ALLOWED("fmi2SetRealInputDerivatives", ~0);
    if (nvr == 0) return fmi2OK;
    return fail(I, "fmi2SetRealInputDerivatives: canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    Instance *I = (Instance *)c;
    (void)vr; (void)order; (void)value;
    ALLOWED("fmi2GetRealOutputDerivatives", ~0);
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
    ALLOWED("fmi2GetDirectionalDerivative", ~0);
    return fail(I, "fmi2GetDirectionalDerivative: providesDirectionalDerivative is false");
}

/* ------------------------------------------------------------------ FMU states */
static StateBlob *find_state(Instance *I, void *p) {
    for (StateBlob *s = I->states; s; s = s->next)
        if ((void *)s == p) return s;
    return NULL;
}

static StateBlob *new_state(Instance *I, size_t n_extra) {
    StateBlob *s = calloc(1, sizeof(StateBlob));
    if (!s) return NULL;
    s->real = calloc(I->n_real ? I->n_real : 1, sizeof(double));
    s->integer = calloc(I->n_int ? I->n_int : 1, sizeof(int32_t));
    s->extra = malloc(n_extra ? n_extra : 1);
    if (!s->real || !s->integer || !s->extra) {
        free(s->real); free(s->integer); free(s->extra); free(s);
        return NULL;
    }
    s->magic = STATE_MAGIC;
    s->n_extra = n_extra;
    s->next = I->states;
    I->states = s;
    return s;
}

static void drop_state(Instance *I, StateBlob *s) {
    StateBlob **pp = &I->states;
    while (*pp && *pp != s) pp = &(*pp)->next;
    if (*pp) *pp = s->next;
    s->magic = 0;
    free(s->real); free(s->integer); free(s->extra); free(s);
}

#define STATE_MASK (StepComplete | StepFailed | Terminated)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2GetFMUstate", STATE_MASK);
    if (!FMUstate) return fail(I, "fmi2GetFMUstate: FMUstate is NULL");
    if (*FMUstate && !find_state(I, *FMUstate))
        return fail(I, "fmi2GetFMUstate: *FMUstate is neither NULL nor a state of this "
                    "instance");
    PyGILState g = py.GILEnsure();
    PyObject *r = py.CallMethod(I->slave, "fmi_get_state", NULL);
    char err[1024] = "";
    const char *data = NULL;
    ssize_t n = -1;
    if (r) {
        n = py.BytesSize(r);
        data = n >= 0 ? py.BytesAsString(r) : NULL;
    }
    if (!data) fetch_error(err, sizeof err);
    StateBlob *s = NULL;
    if (data) {
        s = *FMUstate ? (StateBlob *)*FMUstate : NULL;
        if (s && s->n_extra != (size_t)n) {
            char *e = realloc(s->extra, n ? (size_t)n : 1);
            if (e) { s->extra = e; s->n_extra = (size_t)n; } else s = NULL;
        } else if (!s) {
            s = new_state(I, (size_t)n);
        }
        if (s) memcpy(s->extra, data, (size_t)n);
    }
    if (r) py.DecRef(r);
    py.GILRelease(g);
    if (!data) return fail(I, "fmi2GetFMUstate: %s", err);
    if (!s) return fail(I, "fmi2GetFMUstate: out of memory");
    memcpy(s->real, I->real, I->n_real * sizeof(double));
    memcpy(s->integer, I->integer, I->n_int * sizeof(int32_t));
    s->time = I->time;
    *FMUstate = s;
    return fmi2OK;
}

static fmi2Status restore(Instance *I, const char *call, const double *real,
                          const int32_t *integer, double time, const char *extra,
                          size_t n_extra) {
    memcpy(I->real, real, I->n_real * sizeof(double));
    memcpy(I->integer, integer, I->n_int * sizeof(int32_t));
    PyGILState g = py.GILEnsure();
    PyObject *b = py.BytesFromStringAndSize(extra, (ssize_t)n_extra);
    PyObject *r = b ? py.CallMethod(I->slave, "fmi_set_state", "Od", b, time) : NULL;
    if (b) py.DecRef(b);
    long st = 3;
    char err[1024] = "";
    if (r) { st = py.LongAsLong(r); py.DecRef(r); }
    else fetch_error(err, sizeof err);
    py.GILRelease(g);
    if (!r) return fail(I, "%s: internal error in the Python slave: %s", call, err);
    if (st != 0 && st != 1) return fail(I, "%s: the state could not be restored", call);
    I->time = time;
    I->state = StepComplete;
    return (fmi2Status)st;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2SetFMUstate", Instantiated | InitializationMode | STATE_MASK | Error);
    StateBlob *s = find_state(I, FMUstate);
    if (!s) return fail(I, "fmi2SetFMUstate: not a state of this instance (from "
                        "fmi2GetFMUstate or fmi2DeSerializeFMUstate, not yet freed)");
    return restore(I, "fmi2SetFMUstate", s->real, s->integer, s->time, s->extra, s->n_extra);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2FreeFMUstate", ~0);
    if (!FMUstate) return fail(I, "fmi2FreeFMUstate: FMUstate is NULL");
    if (!*FMUstate) return fmi2OK;
    StateBlob *s = find_state(I, *FMUstate);
    if (!s) return fail(I, "fmi2FreeFMUstate: *FMUstate is not a state of this instance");
    drop_state(I, s);
    *FMUstate = NULL;
    return fmi2OK;
}

/* serialized layout (little-endian host order):
 *   "FLXAFMU1" | u32 guid length | guid | u64 n_real | u64 n_int | u64 n_extra | f64 time
 *   | real[] | int32[] | extra[] | u64 FNV-1a checksum of everything before */
static const char SER_MAGIC[8] = {'F', 'L', 'X', 'A', 'F', 'M', 'U', '1'};

static uint64_t fnv1a(const unsigned char *p, size_t n) {
    uint64_t h = 0xcbf29ce484222325ULL;
    for (size_t i = 0; i < n; i++) { h ^= p[i]; h *= 0x100000001b3ULL; }
    return h;
}

static size_t ser_size(Instance *I, const StateBlob *s) {
    return 8 + 4 + strlen(FLEXARM_GUID) + 3 * 8 + 8 + I->n_real * 8 + I->n_int * 4
           + s->n_extra + 8;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2SerializedFMUstateSize", ~0);
    StateBlob *s = find_state(I, FMUstate);
    if (!s) return fail(I, "fmi2SerializedFMUstateSize: not a state of this instance");
    if (!size) return fail(I, "fmi2SerializedFMUstateSize: size is NULL");
    *size = ser_size(I, s);
    return fmi2OK;
}

#define PUT(ptr, n) do { memcpy(q, (ptr), (n)); q += (n); } while (0)

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte data[],
                                 size_t size) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2SerializeFMUstate", ~0);
    StateBlob *s = find_state(I, FMUstate);
    if (!s) return fail(I, "fmi2SerializeFMUstate: not a state of this instance");
    size_t need = ser_size(I, s);
    if (!data || size < need)
        return fail(I, "fmi2SerializeFMUstate: the buffer has %zu bytes, the state needs %zu",
                    size, need);
    unsigned char *q = (unsigned char *)data;
    uint32_t gl = (uint32_t)strlen(FLEXARM_GUID);
    uint64_t nr = I->n_real, ni = I->n_int, ne = s->n_extra;
    PUT(SER_MAGIC, 8); PUT(&gl, 4); PUT(FLEXARM_GUID, gl);
    PUT(&nr, 8); PUT(&ni, 8); PUT(&ne, 8); PUT(&s->time, 8);
    PUT(s->real, nr * 8); PUT(s->integer, ni * 4); PUT(s->extra, ne);
    uint64_t h = fnv1a((const unsigned char *)data, (size_t)(q - (unsigned char *)data));
    PUT(&h, 8);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED("fmi2DeSerializeFMUstate", ~0);
    const unsigned char *p = (const unsigned char *)serializedState;
    const char *what = NULL;
    uint32_t gl = 0;
    uint64_t nr = 0, ni = 0, ne = 0, h;
    double time;
    size_t glen = strlen(FLEXARM_GUID), head = 8 + 4 + glen + 4 * 8;
    if (!FMUstate) return fail(I, "fmi2DeSerializeFMUstate: FMUstate is NULL");
    if (!p) what = "serializedState is NULL";
    else if (size < head + 8) what = "it is too short to be a state of this FMU";
    else if (memcmp(p, SER_MAGIC, 8)) what = "it is not a flexarm FMU state";
    else {
        memcpy(&gl, p + 8, 4);
        if (gl != glen || memcmp(p + 12, FLEXARM_GUID, glen))
            what = "it was saved by another FMU (GUID differs)";
    }
    if (!what) {
        const unsigned char *r = p + 12 + glen;
        memcpy(&nr, r, 8); memcpy(&ni, r + 8, 8); memcpy(&ne, r + 16, 8);
        memcpy(&time, r + 24, 8);
        if (nr != I->n_real || ni != I->n_int || ne > size)
            what = "its variable counts do not match this FMU";
        else if (size != head + nr * 8 + ni * 4 + ne + 8)
            what = "its length does not match its contents (truncated or padded)";
        else {
            memcpy(&h, p + size - 8, 8);
            if (h != fnv1a(p, size - 8)) what = "its checksum does not match (corrupted)";
            else if (!isfinite(time)) what = "its time is not finite";
        }
    }
    if (what)
        return fail(I, "fmi2DeSerializeFMUstate: the %zu bytes are not a valid state: %s",
                    size, what);
    if (*FMUstate && !find_state(I, *FMUstate))
        return fail(I, "fmi2DeSerializeFMUstate: *FMUstate is neither NULL nor a state of "
                    "this instance");
    if (*FMUstate) drop_state(I, (StateBlob *)*FMUstate);
    StateBlob *s = new_state(I, (size_t)ne);
    if (!s) return fail(I, "fmi2DeSerializeFMUstate: out of memory");
    const unsigned char *r = p + head;
    memcpy(s->real, r, nr * 8);
    memcpy(s->integer, r + nr * 8, ni * 4);
    memcpy(s->extra, r + nr * 8 + ni * 4, ne);
    s->time = time;
    *FMUstate = s;
    return fmi2OK;
}
