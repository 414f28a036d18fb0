/* fmi2_states.c: FMU states of the native FMI layer (fmi2Get/Set/FreeFMUstate and
 * their serialization). */
#include "fmi2_layer.h"

#define STATE_MAGIC 0x464c584153544154ULL   /* "FLXASTAT" */

/* ------------------------------------------------------------------ FMU states */
void free_states(Instance *I) {
    StateBlob *s = I->states;
    while (s) {
        StateBlob *next = s->next;
        s->magic = 0;
        free(s->real); free(s->integer); free(s->extra); free(s);
        s = next;
    }
    I->states = NULL;
}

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


fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2GetFMUstate);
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
    ALLOWED(fmi2SetFMUstate);
    StateBlob *s = find_state(I, FMUstate);
    if (!s) return fail(I, "fmi2SetFMUstate: not a state of this instance (from "
                        "fmi2GetFMUstate or fmi2DeSerializeFMUstate, not yet freed)");
    return restore(I, "fmi2SetFMUstate", s->real, s->integer, s->time, s->extra, s->n_extra);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi2FreeFMUstate);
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
    ALLOWED(fmi2SerializedFMUstateSize);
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
    ALLOWED(fmi2SerializeFMUstate);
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
    ALLOWED(fmi2DeSerializeFMUstate);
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
