/* fmi2_states.c: FMU states of the native FMI layer (fmi2Get/Set/FreeFMUstate and
 * their serialization).
 *
 * A state is a copy of the value buffers, of which variables the host has set, of the
 * FMI state (Instantiated, InitializationMode, or a state after initialization), of the
 * times, and of the slave's internal state (bytes from Slave.fmi_get_state).  States may
 * be taken and restored in every state but Fatal (fmi2_calls.h).  A state is restored in
 * two phases: every value is checked against the variable table first (range, finite),
 * before anything is copied or allocated from it; then it is committed, and when the
 * slave refuses it (its internal state does not fit the model its parameters make) the
 * instance's previous values and internal state are put back.  A restored state resumes
 * in the phase it was taken in: Instantiated, InitializationMode, or StepComplete for a
 * state taken after initialization (also in StepFailed, Terminated or Error; a state
 * taken in Error before initialization ended resumes before it).
 */
#include "fmi2_layer.h"

#define STATE_MAGIC 0x464c584153544154ULL   /* "FLXASTAT" */

/* ------------------------------------------------------------------ blobs */
void free_states(Instance *I) {
    StateBlob *s = I->states;
    while (s) {
        StateBlob *next = s->next;
        s->magic = 0;
        free(s->real); free(s->integer); free(s->was_set); free(s->extra); free(s);
        s = next;
    }
    I->states = NULL;
}

static StateBlob *find_state(Instance *I, void *p) {
    for (StateBlob *s = I->states; s; s = s->next)
        if ((void *)s == p) return s;
    return NULL;
}

/* a new blob, not yet in the instance's list (link_state) */
static StateBlob *alloc_state(Instance *I, size_t n_extra) {
    StateBlob *s = calloc(1, sizeof(StateBlob));
    if (!s) return NULL;
    s->real = calloc(I->n_real ? I->n_real : 1, sizeof(double));
    s->integer = calloc(I->n_int ? I->n_int : 1, sizeof(int32_t));
    s->was_set = calloc(I->n_vars ? I->n_vars : 1, 1);
    s->extra = malloc(n_extra ? n_extra : 1);
    if (!s->real || !s->integer || !s->was_set || !s->extra) {
        free(s->real); free(s->integer); free(s->was_set); free(s->extra); free(s);
        return NULL;
    }
    s->magic = STATE_MAGIC;
    s->n_extra = n_extra;
    return s;
}

static void link_state(Instance *I, StateBlob *s) {
    s->next = I->states;
    I->states = s;
}

static void drop_state(Instance *I, StateBlob *s) {
    StateBlob **pp = &I->states;
    while (*pp && *pp != s) pp = &(*pp)->next;
    if (*pp) *pp = s->next;
    s->magic = 0;
    free(s->real); free(s->integer); free(s->was_set); free(s->extra); free(s);
}

/* The slave's internal state as new bytes (malloc, *n bytes), or NULL after logging:
 * GIL taken here.  *st: fmi2Error, or fmi2Fatal when the interpreter failed. */
static char *slave_state(Instance *I, const char *call, size_t *n, fmi2Status *st) {
    PyGILState g = py.GILEnsure();
    PyObject *r = py.CallMethod(I->slave, "fmi_get_state", NULL);
    char *out = NULL;
    *st = fmi2Error;
    if (!r) {
        *st = slave_failed(I, call);
        py.GILRelease(g);
        report_failure(I);
        return NULL;
    }
    ssize_t len = py.BytesSize(r);
    const char *data = len >= 0 ? py.BytesAsString(r) : NULL;
    if (!data) {
        py.ErrClear();                 /* None: the slave logged why */
    } else if ((out = malloc(len ? (size_t)len : 1)) != NULL) {
        memcpy(out, data, (size_t)len);
        *n = (size_t)len;
    }
    py.DecRef(r);
    py.GILRelease(g);
    if (!out && data) logf_(I, fmi2Error, "%s: out of memory", call);
    return out;
}

fmi2Status core_get_state(Instance *I, const char *call, void **FMUstate) {
    if (!FMUstate) return fail(I, "%s: FMUstate is NULL", call);
    StateBlob *s = *FMUstate ? find_state(I, *FMUstate) : NULL;
    if (*FMUstate && !s)
        return fail(I, "%s: *FMUstate is neither NULL nor a state of this instance", call);
    size_t n = 0;
    fmi2Status st;
    char *extra = slave_state(I, call, &n, &st);
    if (!extra) return st == fmi2Fatal ? st
        : fail(I, "%s: the slave's state could not be taken (see above)", call);
    if (!s) {
        if (!(s = alloc_state(I, 0))) { free(extra); return fail(I, "%s: out of memory",
                                                                 call); }
        link_state(I, s);
    }
    free(s->extra);
    s->extra = extra;
    s->n_extra = n;
    memcpy(s->real, I->real, I->n_real * sizeof(double));
    memcpy(s->integer, I->integer, I->n_int * sizeof(int32_t));
    memcpy(s->was_set, I->was_set, I->n_vars);
    s->time = I->time;
    s->start_time = I->start_time;
    s->fmi_state = I->phase;
    *FMUstate = s;
    return fmi2OK;
}

/* Phase one: whether the values of a state fit this FMU's table (every Real finite,
 * parameters and inputs in their ranges, Booleans 0 or 1, times finite, the FMI state
 * one this layer has).  NULL, or why not. */
static const char *check_values(Instance *I, const double *real, const int32_t *integer,
                                const uint8_t *was_set, double time, double start_time,
                                int fmi_state, char *buf, size_t n) {
    if (!isfinite(time) || !isfinite(start_time)) return "its time is not finite";
    if (fmi_state != Instantiated && fmi_state != InitializationMode
        && fmi_state != StepComplete)
        return "its FMI state is not one of this FMU's";
    for (size_t v = 0; v < I->n_vars; v++) {
        int t = I->info[3 * v], f = I->info[3 * v + 1], off = I->info[3 * v + 2];
        int settable = f & (F_SET_INST | F_SET_INIT | F_SET_STEP);
        double x = t == T_REAL ? real[off] : (double)integer[off];
        char xs[40], rng[100];
        if (was_set[v] > 1) return "its record of set variables is not 0/1";
        if (t == T_REAL && !isfinite(x)) {
            snprintf(buf, n, "%s = %s is not finite", I->names[v], repr(x, xs, sizeof xs));
            return buf;
        }
        if (t == T_BOOLEAN && x != 0.0 && x != 1.0) {
            snprintf(buf, n, "Boolean %s = %d is neither 0 nor 1", I->names[v], (int)x);
            return buf;
        }
        if (settable && !in_range(I, (fmi2ValueReference)v, x)) {
            range_text(I, (fmi2ValueReference)v, rng, sizeof rng);
            if (t == T_REAL) repr(x, xs, sizeof xs);
            else snprintf(xs, sizeof xs, "%d", (int)x);
            snprintf(buf, n, "%s = %s is outside the valid range %s", I->names[v], xs, rng);
            return buf;
        }
    }
    return NULL;
}

/* the slave's half of a restore (GIL taken here); fmi2OK/Warning, Error or Fatal */
static fmi2Status slave_restore(Instance *I, const char *call, const char *extra,
                                size_t n_extra, double time, double start_time, int mode) {
    PyGILState g = py.GILEnsure();
    PyObject *b = py.BytesFromStringAndSize(extra, (ssize_t)n_extra);
    PyObject *r = b ? py.CallMethod(I->slave, "fmi_set_state", "Oddi", b, time, start_time,
                                    mode) : NULL;
    if (b) py.DecRef(b);
    if (!r) {
        fmi2Status st = slave_failed(I, call);
        py.GILRelease(g);
        report_failure(I);
        return st;
    }
    long st = py.LongAsLong(r);
    py.DecRef(r);
    if (st == -1) py.ErrClear();
    py.GILRelease(g);
    return (st == 0 || st == 1) ? (fmi2Status)st : fmi2Error;
}

static int mode_of(int fmi_state) {
    return fmi_state == Instantiated ? 0 : fmi_state == InitializationMode ? 1 : 2;
}

/* Phase two: commit the state; on a refusal by the slave put the previous values and
 * internal state back (the instance then is in Error, with its previous values). */
static fmi2Status restore(Instance *I, const char *call, const StateBlob *s) {
    char why[300];
    const char *bad = check_values(I, s->real, s->integer, s->was_set, s->time,
                                   s->start_time, s->fmi_state, why, sizeof why);
    if (bad) return fail(I, "%s: the state is not valid for this FMU: %s", call, bad);
    /* the present, to put back if the slave refuses the state */
    double *real = malloc((I->n_real ? I->n_real : 1) * sizeof(double));
    int32_t *integer = malloc((I->n_int ? I->n_int : 1) * sizeof(int32_t));
    uint8_t *was_set = malloc(I->n_vars ? I->n_vars : 1);
    size_t n_old = 0;
    fmi2Status st = fmi2OK;
    char *old = NULL;
    if (real && integer && was_set) old = slave_state(I, call, &n_old, &st);
    if (!old) {
        free(real); free(integer); free(was_set);
        return st == fmi2Fatal ? st : fail(I, "%s: the present state could not be kept "
                                           "(see above): nothing restored", call);
    }
    memcpy(real, I->real, I->n_real * sizeof(double));
    memcpy(integer, I->integer, I->n_int * sizeof(int32_t));
    memcpy(was_set, I->was_set, I->n_vars);
    int old_phase = I->phase;
    double old_time = I->time, old_start = I->start_time;

    memcpy(I->real, s->real, I->n_real * sizeof(double));
    memcpy(I->integer, s->integer, I->n_int * sizeof(int32_t));
    memcpy(I->was_set, s->was_set, I->n_vars);
    st = slave_restore(I, call, s->extra, s->n_extra, s->time, s->start_time,
                       mode_of(s->fmi_state));
    if (st <= fmi2Warning) {
        I->time = s->time;
        I->start_time = s->start_time;
        I->state = I->phase = s->fmi_state;
        I->flags[1] = 0;
    } else if (st == fmi2Error) {
        memcpy(I->real, real, I->n_real * sizeof(double));
        memcpy(I->integer, integer, I->n_int * sizeof(int32_t));
        memcpy(I->was_set, was_set, I->n_vars);
        fmi2Status back = slave_restore(I, call, old, n_old, old_time, old_start,
                                        mode_of(old_phase));
        I->time = old_time;
        I->start_time = old_start;
        if (back == fmi2Fatal) st = back;
        else if (back > fmi2Warning) {
            I->state = Fatal;
            logf_(I, fmi2Fatal, "%s: the slave refused the state and then its previous "
                  "one (see above): the instance cannot continue, free it", call);
            st = fmi2Fatal;
        } else st = fail(I, "%s: the slave refused the state (see above); the instance "
                         "keeps its previous values", call);
    }
    free(real); free(integer); free(was_set); free(old);
    return st;
}

#if FLEXARM_FMI == 3
#define GET_STATE_CALLS "fmi3GetFMUState or fmi3DeserializeFMUState"
#else
#define GET_STATE_CALLS "fmi2GetFMUstate or fmi2DeSerializeFMUstate"
#endif

fmi2Status core_set_state(Instance *I, const char *call, void *FMUstate) {
    StateBlob *s = find_state(I, FMUstate);
    if (!s) return fail(I, "%s: not a state of this instance (from " GET_STATE_CALLS
                        ", not yet freed)", call);
    return restore(I, call, s);
}

fmi2Status core_free_state(Instance *I, const char *call, void **FMUstate) {
    if (!FMUstate) return fail(I, "%s: FMUstate is NULL", call);
    if (!*FMUstate) return fmi2OK;
    StateBlob *s = find_state(I, *FMUstate);
    if (!s) return fail(I, "%s: *FMUstate is not a state of this instance", call);
    drop_state(I, s);
    *FMUstate = NULL;
    return fmi2OK;
}

/* ------------------------------------------------------------------ serialization */
/* layout (little-endian host order):
 *   "FLXAFMU2" | u32 guid length | guid | u64 n_real | u64 n_int | u64 n_vars
 *   | u64 n_extra | f64 time | f64 start time | i32 FMI state | real[] | int32[]
 *   | u8 was_set[] | extra[] | u64 FNV-1a checksum of everything before */
static const char SER_MAGIC[8] = {'F', 'L', 'X', 'A', 'F', 'M', 'U', '2'};

static uint64_t fnv1a(const unsigned char *p, size_t n) {
    uint64_t h = 0xcbf29ce484222325ULL;
    for (size_t i = 0; i < n; i++) { h ^= p[i]; h *= 0x100000001b3ULL; }
    return h;
}

static size_t ser_head(void) { return 8 + 4 + strlen(FLEXARM_GUID) + 4 * 8 + 2 * 8 + 4; }

static size_t ser_size(Instance *I, const StateBlob *s) {
    return ser_head() + I->n_real * 8 + I->n_int * 4 + I->n_vars + s->n_extra + 8;
}

fmi2Status core_state_size(Instance *I, const char *call, void *FMUstate, size_t *size) {
    StateBlob *s = find_state(I, FMUstate);
    if (!s) return fail(I, "%s: not a state of this instance", call);
    if (!size) return fail(I, "%s: size is NULL", call);
    *size = ser_size(I, s);
    return fmi2OK;
}

#define PUT(ptr, n) do { memcpy(q, (ptr), (n)); q += (n); } while (0)

fmi2Status core_serialize(Instance *I, const char *call, void *FMUstate, char data[],
                          size_t size) {
    StateBlob *s = find_state(I, FMUstate);
    if (!s) return fail(I, "%s: not a state of this instance", call);
    size_t need = ser_size(I, s);
    if (!data || size < need)
        return fail(I, "%s: the buffer has %zu bytes, the state needs %zu", call, size, need);
    unsigned char *q = (unsigned char *)data;
    uint32_t gl = (uint32_t)strlen(FLEXARM_GUID);
    uint64_t nr = I->n_real, ni = I->n_int, nv = I->n_vars, ne = s->n_extra;
    int32_t fs = s->fmi_state;
    PUT(SER_MAGIC, 8); PUT(&gl, 4); PUT(FLEXARM_GUID, gl);
    PUT(&nr, 8); PUT(&ni, 8); PUT(&nv, 8); PUT(&ne, 8);
    PUT(&s->time, 8); PUT(&s->start_time, 8); PUT(&fs, 4);
    PUT(s->real, nr * 8); PUT(s->integer, ni * 4); PUT(s->was_set, nv); PUT(s->extra, ne);
    uint64_t h = fnv1a((const unsigned char *)data, (size_t)(q - (unsigned char *)data));
    PUT(&h, 8);
    return fmi2OK;
}

/* The bytes' form (magic, GUID, counts equal to this instance's, length, checksum) is
 * checked before anything is allocated, so every size comes from the instance; the
 * values are checked in the new state before it is kept.  *FMUstate is replaced only by
 * a complete valid state: on failure it is as the caller passed it. */
fmi2Status core_deserialize(Instance *I, const char *call, const char serializedState[],
                            size_t size, void **FMUstate) {
    const unsigned char *p = (const unsigned char *)serializedState;
    const char *what = NULL;
    char why[300];
    uint32_t gl = 0;
    uint64_t nr = 0, ni = 0, nv = 0, ne = 0, h;
    double time = 0, start = 0;
    int32_t fs = 0;
    size_t glen = strlen(FLEXARM_GUID), head = ser_head();
    if (!FMUstate) return fail(I, "%s: FMUstate is NULL", call);
    if (*FMUstate && !find_state(I, *FMUstate))
        return fail(I, "%s: *FMUstate is neither NULL nor a state of this instance", call);
    if (!p) what = "serializedState is NULL";
    else if (size < head + 8) what = "it is too short to be a state of this FMU";
    else if (memcmp(p, SER_MAGIC, 8)) what = "it is not a flexarm FMU state of this version";
    else {
        memcpy(&gl, p + 8, 4);
        if (gl != glen || memcmp(p + 12, FLEXARM_GUID, glen))
            what = "it was saved by another FMU (GUID differs)";
    }
    if (!what) {
        const unsigned char *r = p + 12 + glen;
        memcpy(&nr, r, 8); memcpy(&ni, r + 8, 8); memcpy(&nv, r + 16, 8);
        memcpy(&ne, r + 24, 8); memcpy(&time, r + 32, 8); memcpy(&start, r + 40, 8);
        memcpy(&fs, r + 48, 4);
        if (nr != I->n_real || ni != I->n_int || nv != I->n_vars || ne > size)
            what = "its variable counts do not match this FMU";
        else if (size != head + nr * 8 + ni * 4 + nv + ne + 8)
            what = "its length does not match its contents (truncated or padded)";
        else {
            memcpy(&h, p + size - 8, 8);
            if (h != fnv1a(p, size - 8)) what = "its checksum does not match (corrupted)";
        }
    }
    /* the blob's sizes are the instance's (checked above), so it is allocated before
     * its values are checked, and freed when they are not valid */
    StateBlob *s = what ? NULL : alloc_state(I, (size_t)ne);
    if (!what && !s) return fail(I, "%s: out of memory", call);
    if (!what) {
        const unsigned char *r = p + head;
        memcpy(s->real, r, nr * 8);
        memcpy(s->integer, r + nr * 8, ni * 4);
        memcpy(s->was_set, r + nr * 8 + ni * 4, nv);
        memcpy(s->extra, r + nr * 8 + ni * 4 + nv, ne);
        s->time = time;
        s->start_time = start;
        s->fmi_state = fs;
        what = check_values(I, s->real, s->integer, s->was_set, time, start, fs, why,
                            sizeof why);
        if (what) drop_state(I, s);
    }
    if (what)
        return fail(I, "%s: the %zu bytes are not a valid state: %s", call, size, what);
    if (*FMUstate) drop_state(I, (StateBlob *)*FMUstate);
    link_state(I, s);
    *FMUstate = s;
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMI 2.0 entry points */
#if FLEXARM_FMI == 2
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2GetFMUstate);
    return core_get_state(I, "fmi2GetFMUstate", FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2SetFMUstate);
    return core_set_state(I, "fmi2SetFMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2FreeFMUstate);
    return core_free_state(I, "fmi2FreeFMUstate", FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2SerializedFMUstateSize);
    return core_state_size(I, "fmi2SerializedFMUstateSize", FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte data[],
                                 size_t size) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2SerializeFMUstate);
    return core_serialize(I, "fmi2SerializeFMUstate", FMUstate, data, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2DeSerializeFMUstate);
    return core_deserialize(I, "fmi2DeSerializeFMUstate", serializedState, size, FMUstate);
}
#endif
