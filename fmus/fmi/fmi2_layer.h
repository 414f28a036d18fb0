/* fmi2_layer.h: what the parts of the native FMI layer share (fmi2native.c: the shared
 * core and the FMI 2.0 entry points; fmi3native.c: the FMI 3.0 entry points on the same
 * core; fmi2_python.c: the embedded interpreter; fmi2_states.c: FMU states;
 * fmi2_calls.h: which call is allowed in which state).  FLEXARM_FMI (2, the default, or
 * 3) chooses the edition a binary is built for: one edition's entry points per binary. */
#ifndef FLEXARM_FMI2_LAYER_H
#define FLEXARM_FMI2_LAYER_H
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <time.h>

#ifndef FLEXARM_FMI
#define FLEXARM_FMI 2
#endif
#include "fmi2Functions.h"          /* the core's types (fmi2Status ...) in both editions */
#if FLEXARM_FMI == 3
#include "fmi3Functions.h"
#define FMI_PREFIX "fmi3"
#else
#define FMI_PREFIX "fmi2"
#endif

/* glibc 2.34 moved dlopen, dlsym and dlerror into libc under the version GLIBC_2.34.
 * The binary binds the base versions instead (libdl.so.2 provides them before 2.34,
 * libc keeps them after), so that it loads on older systems (docs/fmi.md: the oldest
 * glibc, checked on the symbol versions by tests/test_build.py). */
#if defined(__GLIBC__) && defined(__x86_64__)
__asm__(".symver dlopen,dlopen@GLIBC_2.2.5");
__asm__(".symver dlsym,dlsym@GLIBC_2.2.5");
__asm__(".symver dlerror,dlerror@GLIBC_2.2.5");
#elif defined(__GLIBC__) && defined(__aarch64__)
__asm__(".symver dlopen,dlopen@GLIBC_2.17");
__asm__(".symver dlsym,dlsym@GLIBC_2.17");
__asm__(".symver dlerror,dlerror@GLIBC_2.17");
#endif

#ifndef FLEXARM_GUID
#error FLEXARM_GUID must be defined
#endif

/* ------------------------------------------------------------------ Python C API */
typedef struct _object PyObject;
/* PyStatus, as Python 3.8-3.13 define it */
typedef struct { int type; const char *func; const char *err_msg; int exitcode; } PyStatusT;
typedef int PyGILState;

typedef struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void *(*EvalSaveThread)(void);
    PyGILState (*GILEnsure)(void);
    void (*GILRelease)(PyGILState);
    void (*SetPythonHome)(const wchar_t *);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    const char *(*GetVersion)(void);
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
    int (*ErrGivenMatches)(PyObject *, PyObject *);
    void (*ErrSetInterrupt)(void);
    PyObject *(*ObjectStr)(PyObject *);
    const char *(*UnicodeAsUTF8)(PyObject *);
    void (*DecRef)(PyObject *);
    void (*IncRef)(PyObject *);
    void (*RestoreThread)(void *);
    /* the initialization API of Python >= 3.8 (optional; PyStatus returned by value) */
    void (*PreConfigInitPython)(void *);
    PyStatusT (*PreInitialize)(const void *);
    void (*ConfigInitPython)(void *);
    PyStatusT (*InitializeFromConfig)(const void *);
    void (*ConfigClear)(void *);
} PyApi;

#define Py_file_input 257

extern PyApi py;
extern int py_api;                  /* API resolved */
extern int py_started;              /* the interpreter was started here (a C host) */

int python_ready(char *err, size_t n);
void fetch_error(char *buf, size_t n);
void fetch_error_kind(char *buf, size_t n, int *interrupt);
const char *env_or(const char *name, const char *fallback);
PyObject *boot_module(void);

/* ------------------------------------------------------------------ instance */
typedef enum {
    Instantiated = 1 << 0, InitializationMode = 1 << 1, StepComplete = 1 << 2,
    StepFailed = 1 << 3, Terminated = 1 << 4, Error = 1 << 5, Fatal = 1 << 6,
    EventMode = 1 << 7                         /* FMI 3.0 only */
} State;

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

/* an FMU state (fmi2_states.c) */
typedef struct StateBlob StateBlob;
struct StateBlob {
    uint64_t magic;
    StateBlob *next;
    double time, start_time;
    int fmi_state;                /* the state a restore resumes in: Instantiated,
                                     InitializationMode or StepComplete (the phase) */
    size_t n_extra;
    double *real;
    int32_t *integer;
    uint8_t *was_set;
    char *extra;                  /* the slave's internal state */
};

typedef struct {
    char *name;
    fmi2CallbackLogger logger;    /* FMI 2.0's logger, or NULL */
    void *logger3;                /* FMI 3.0's fmi3LogMessageCallback, or NULL */
    fmi2ComponentEnvironment env;
    int logging_on;
    int categories;               /* bit mask over CATEGORIES */
    int state;
    int phase;                    /* Instantiated, InitializationMode or StepComplete: how
                                     far initialization got (errors leave it as it is) */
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
    const int32_t *dims;          /* FMI 3.0: [vr] the number of elements of the variable
                                     whose value reference is vr (its first element), 0
                                     for the other elements of an array */
    int event_mode_used;          /* FMI 3.0: the host handles events (Event Mode) */
    int clock_active;             /* FMI 3.0: the sample clock set active in Event Mode */
    StateBlob *states;
    int interrupted;              /* a KeyboardInterrupt is on its way to the host: this
                                     call logs nothing more */
    char pending[1200];           /* slave_failed's message, logged by report_failure */
    fmi2Status pending_status;
    int pending_interrupt;
} Instance;

const char *state_name(int s);
void emit(Instance *I, fmi2Status status, const char *category, const char *msg);
void logf_(Instance *I, fmi2Status status, const char *fmt, ...);
fmi2Status fail(Instance *I, const char *fmt, ...);
fmi2Status errored(Instance *I, fmi2Status s);
fmi2Status slave_failed(Instance *I, const char *what);
void report_failure(Instance *I);
fmi2Status call_slave(Instance *I, const char *method, const char *fmt, ...);
const char *repr(double x, char *buf, size_t n);
int in_range(Instance *I, fmi2ValueReference v, double x);
void range_text(Instance *I, fmi2ValueReference v, char *buf, size_t n);
void free_states(Instance *I);

/* the core of the calls, shared by both editions (fmi2native.c, fmi2_states.c); `call`
 * is the name of the entry point, for messages */
Instance *instance_new(const char *name, int logging_on);
int instance_start(Instance *I, const char *call, const char *guid, const char *resources);
void free_instance(Instance *I);
fmi2Status core_set_debug_logging(Instance *I, const char *call, int on, size_t n,
                                  const char *const categories[]);
fmi2Status core_setup(Instance *I, const char *call, double start, int stop_defined,
                      double stop);
fmi2Status core_enter_initialization(Instance *I);
fmi2Status core_exit_initialization(Instance *I, int state_after);
fmi2Status core_terminate(Instance *I, const char *call);
fmi2Status core_reset(Instance *I);
fmi2Status core_get(Instance *I, const char *call, const fmi2ValueReference vr[], size_t nvr,
                    void *value, int t);
fmi2Status core_set(Instance *I, const char *call, const fmi2ValueReference vr[], size_t nvr,
                    const void *value, int t);
fmi2Status core_do_step(Instance *I, const char *call, double t, double h);
fmi2Status core_sample_at(Instance *I, const char *call);
double core_sample_tol(double T_s, double t);
int core_sample_due(Instance *I, double t);
fmi2Status core_get_state(Instance *I, const char *call, void **state);
fmi2Status core_set_state(Instance *I, const char *call, void *state);
fmi2Status core_free_state(Instance *I, const char *call, void **state);
fmi2Status core_state_size(Instance *I, const char *call, void *state, size_t *size);
fmi2Status core_serialize(Instance *I, const char *call, void *state, char data[],
                          size_t size);
fmi2Status core_deserialize(Instance *I, const char *call, const char data[], size_t size,
                            void **state);
extern const char *const TYPE_NAMES[3];

#include "fmi2_calls.h"

#endif
