/* A minimal FMI 3.0 co-simulation host in C (dlopen, no Python, no LD_PRELOAD), for the
 * tests: the script language of tests/c_host/fmi2_host.c (one command a line, one
 * output line per command: its name, the status it returned and, for getters, the
 * values), for FMI 3.0 FMUs; tests/fmi3_script.py is its twin through fmpy.
 *
 * usage: fmi3_host DIR MODEL TOKEN < script
 *
 * A value reference token is VR (a scalar) or VR*N (an array of N elements: setr sets
 * all N to the value, getr reads N values).  The commands of fmi2_host.c, with FMI 3.0
 * meanings:
 *   inst | inst_me | inst_guid T | inst_uri PATH   fmi3InstantiateCoSimulation (model
 *                                  exchange | token T | resourcePath PATH)
 *   inst_em                        instantiate with eventModeUsed = true
 *   setup T                        the start time of the next enter (no call; status 0)
 *   enter | exit | term | reset | free
 *   step T H                       fmi3DoStep; prints eventHandlingNeeded
 *   setr VR X | seti VR N | setb VR B | getr VR... | geti VR... | getb VR...
 *   gets | sets | frees | frees_stale | sets_bogus | frees_bogus | ser | deser
 *   mangle ... | save PATH | load PATH       as in fmi2_host.c
 *   rstatus                        the lastSuccessfulTime of the last fmi3DoStep
 *   event | update | stepmode      fmi3EnterEventMode | fmi3UpdateDiscreteStates (prints
 *                                  nextEventTime) | fmi3EnterStepMode
 *   setclock VR | interval VR      fmi3SetClock(active) | fmi3GetIntervalDecimal
 *   config | getf32 VR             fmi3EnterConfigurationMode | fmi3GetFloat32
 *   case NAME                      as in fmi2_host.c
 * Status -1 means "no instance".  Exit status 0 unless the host itself fails.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "host_buffer.h"

/* FMI 3.0's message is plain text (not a format) */
static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                        fmi3String message) {
    (void)env;
    fprintf(stderr, "[c_host %d %s] %s\n", (int)status, category, message);
}

/* "VR" or "VR*N": the value reference, *n its element count */
static fmi3ValueReference vr_of(const char *tok, size_t *n) {
    char *end;
    fmi3ValueReference vr = (fmi3ValueReference)strtoul(tok, &end, 10);
    *n = *end == '*' ? (size_t)strtoul(end + 1, NULL, 10) : 1;
    return vr;
}

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc < 4) { fprintf(stderr, "usage: fmi3_host DIR MODEL TOKEN < script\n"); return 1; }
    const char *dir = argv[1], *model = argv[2], *token = argv[3];
    char path[4096], res[4096];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, model);
    snprintf(res, sizeof res, "%s/resources/", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi3InstantiateCoSimulation) LOAD(fmi3InstantiateModelExchange)
    LOAD(fmi3EnterInitializationMode) LOAD(fmi3ExitInitializationMode)
    LOAD(fmi3SetFloat64) LOAD(fmi3GetFloat64) LOAD(fmi3SetInt32) LOAD(fmi3GetInt32)
    LOAD(fmi3SetBoolean) LOAD(fmi3GetBoolean) LOAD(fmi3GetFloat32)
    LOAD(fmi3DoStep) LOAD(fmi3Terminate) LOAD(fmi3Reset) LOAD(fmi3FreeInstance)
    LOAD(fmi3GetFMUState) LOAD(fmi3SetFMUState) LOAD(fmi3FreeFMUState)
    LOAD(fmi3SerializedFMUStateSize) LOAD(fmi3SerializeFMUState)
    LOAD(fmi3DeserializeFMUState) LOAD(fmi3EnterEventMode) LOAD(fmi3UpdateDiscreteStates)
    LOAD(fmi3EnterStepMode) LOAD(fmi3SetClock) LOAD(fmi3GetIntervalDecimal)
    LOAD(fmi3EnterConfigurationMode)

    fmi3Instance c = NULL;
    fmi3FMUState state = NULL, stale = NULL;
    int bogus = 0;
    Buffer b = {NULL, 0};            /* the serialized state (host_buffer.h) */
    double start = 0.0, last = 0.0;
    char line[4096];
    while (fgets(line, sizeof line, stdin)) {
        char *argv2[64];
        int n = 0;
        for (char *t = strtok(line, " \t\r\n"); t && n < 64; t = strtok(NULL, " \t\r\n"))
            argv2[n++] = t;
        if (n == 0) continue;
        const char *cmd = argv2[0];
        int s = -1;
        char values[8192] = "";                 /* 256 values of " %.17g" fit */
        if (!strcmp(cmd, "inst") || !strcmp(cmd, "inst_guid") || !strcmp(cmd, "inst_uri")
            || !strcmp(cmd, "inst_em")) {
            c = fmi3InstantiateCoSimulation("c_host", !strcmp(cmd, "inst_guid") && n > 1
                                            ? argv2[1] : token, !strcmp(cmd, "inst_uri")
                                            && n > 1 ? argv2[1] : res, fmi3False, fmi3True,
                                            !strcmp(cmd, "inst_em"), fmi3False, NULL, 0,
                                            NULL, log_message, NULL);
            s = c ? 0 : 3;
        } else if (!strcmp(cmd, "inst_me")) {
            c = fmi3InstantiateModelExchange("c_host", token, res, fmi3False, fmi3True, NULL,
                                             log_message);
            s = c ? 0 : 3;
        } else if (!strcmp(cmd, "case")) {
            if (c) {
                fmi3Terminate(c);
                fmi3FreeInstance(c);
                c = NULL;
            }
            state = stale = NULL;
            free(b.data);
            b.data = NULL;
            b.n = 0;
            start = 0.0;
            snprintf(values, sizeof values, " %s", n > 1 ? argv2[1] : "");
            fprintf(stderr, "--- case%s\n", values);
            fflush(stderr);
            s = 0;
        } else if (!c && strcmp(cmd, "load") && strcmp(cmd, "mangle")) {
            s = -1;
        } else if (!strcmp(cmd, "setup")) {
            start = num(argv2[1]);
            s = 0;
        } else if (!strcmp(cmd, "enter")) {
            s = fmi3EnterInitializationMode(c, fmi3False, 0.0, start, fmi3False, 0.0);
        } else if (!strcmp(cmd, "exit")) {
            s = fmi3ExitInitializationMode(c);
        } else if (!strcmp(cmd, "term")) {
            s = fmi3Terminate(c);
        } else if (!strcmp(cmd, "reset")) {
            s = fmi3Reset(c);
        } else if (!strcmp(cmd, "free")) {
            fmi3FreeInstance(c);
            c = NULL;
            s = 0;
        } else if (!strcmp(cmd, "step")) {
            fmi3Boolean ev = fmi3False, term = fmi3False, early = fmi3False;
            s = fmi3DoStep(c, num(argv2[1]), num(argv2[2]), fmi3True, &ev, &term, &early,
                           &last);
            sprintf(values, " %d", (int)ev);
        } else if (!strcmp(cmd, "setr") || !strcmp(cmd, "seti") || !strcmp(cmd, "setb")) {
            size_t m;
            fmi3ValueReference vr = vr_of(argv2[1], &m);
            double r[256];
            fmi3Int32 iv[256];
            fmi3Boolean bv[256];
            if (m > 256) { fprintf(stderr, "fmi3_host: %s: at most 256 values\n", cmd); return 2; }
            for (size_t k = 0; k < m; k++) {
                r[k] = num(argv2[2]);
                iv[k] = atoi(argv2[2]);
                bv[k] = atoi(argv2[2]) != 0;
            }
            s = cmd[3] == 'r' ? fmi3SetFloat64(c, &vr, 1, r, m)
              : cmd[3] == 'i' ? fmi3SetInt32(c, &vr, 1, iv, m) : fmi3SetBoolean(c, &vr, 1, bv, m);
        } else if (!strcmp(cmd, "getr") || !strcmp(cmd, "geti") || !strcmp(cmd, "getb")) {
            fmi3ValueReference vr[64];
            double r[256];
            fmi3Int32 iv[256];
            fmi3Boolean bv[256];
            size_t m = 0, total = 0;
            for (int k = 1; k < n && m < 64; k++) {
                size_t e;
                vr[m++] = vr_of(argv2[k], &e);
                total += e;
            }
            if (total > 256) { fprintf(stderr, "fmi3_host: %s: at most 256 values\n", cmd); return 2; }
            s = cmd[3] == 'r' ? fmi3GetFloat64(c, vr, m, r, total)
              : cmd[3] == 'i' ? fmi3GetInt32(c, vr, m, iv, total)
              : fmi3GetBoolean(c, vr, m, bv, total);
            if (s <= fmi3Warning) {
                size_t at = 0;
                for (size_t k = 0; k < total && at < sizeof values; k++)
                    at += (size_t)(cmd[3] == 'r'
                        ? snprintf(values + at, sizeof values - at, " %.17g", r[k])
                        : snprintf(values + at, sizeof values - at, " %d",
                                   cmd[3] == 'i' ? iv[k] : (int)bv[k]));
            }
        } else if (!strcmp(cmd, "getf32")) {
            size_t m;
            fmi3ValueReference vr = vr_of(argv2[1], &m);
            float f[64];
            s = fmi3GetFloat32(c, &vr, 1, f, m);
        } else if (!strcmp(cmd, "gets")) {
            s = fmi3GetFMUState(c, &state);
        } else if (!strcmp(cmd, "sets")) {
            s = fmi3SetFMUState(c, state);
        } else if (!strcmp(cmd, "frees")) {
            stale = state;
            s = fmi3FreeFMUState(c, &state);
        } else if (!strcmp(cmd, "frees_stale")) {
            fmi3FMUState copy = stale;
            s = fmi3FreeFMUState(c, &copy);
        } else if (!strcmp(cmd, "sets_bogus")) {
            s = fmi3SetFMUState(c, (fmi3FMUState)&bogus);
        } else if (!strcmp(cmd, "frees_bogus")) {
            fmi3FMUState p = (fmi3FMUState)&bogus;
            s = fmi3FreeFMUState(c, &p);
        } else if (!strcmp(cmd, "ser")) {
            size_t size = 0;
            s = fmi3SerializedFMUStateSize(c, state, &size);
            if (s == fmi3OK) {
                free(b.data);
                b.data = malloc(size ? size : 1);
                b.n = size;
                s = fmi3SerializeFMUState(c, state, (fmi3Byte *)b.data, b.n);
            }
        } else if (!strcmp(cmd, "deser")) {
            s = fmi3DeserializeFMUState(c, (const fmi3Byte *)b.data, b.n, &state);
        } else if (is_buffer_command(cmd)) {
            s = buffer_command(&b, n, argv2);
        } else if (!strcmp(cmd, "rstatus")) {
            s = 0;
            sprintf(values, " %.17g", last);
        } else if (!strcmp(cmd, "event")) {
            s = fmi3EnterEventMode(c);
        } else if (!strcmp(cmd, "stepmode")) {
            s = fmi3EnterStepMode(c);
        } else if (!strcmp(cmd, "update")) {
            fmi3Boolean need, term, nom, val, defined = fmi3False;
            fmi3Float64 next = 0.0;
            s = fmi3UpdateDiscreteStates(c, &need, &term, &nom, &val, &defined, &next);
            sprintf(values, " %.17g", defined ? next : -1.0);
        } else if (!strcmp(cmd, "setclock")) {
            size_t m;
            fmi3ValueReference vr = vr_of(argv2[1], &m);
            fmi3Clock on = fmi3ClockActive;
            s = fmi3SetClock(c, &vr, 1, &on);
        } else if (!strcmp(cmd, "interval")) {
            size_t m;
            fmi3ValueReference vr = vr_of(argv2[1], &m);
            fmi3Float64 iv = 0.0;
            fmi3IntervalQualifier q = fmi3IntervalNotYetKnown;
            s = fmi3GetIntervalDecimal(c, &vr, 1, &iv, &q);
            if (s <= fmi3Warning) sprintf(values, " %.17g %d", iv, (int)q);
        } else if (!strcmp(cmd, "config")) {
            s = fmi3EnterConfigurationMode(c);
        } else {
            fprintf(stderr, "unknown command %s\n", cmd);
            return 1;
        }
        printf("%s %d%s\n", cmd, s, values);
        fflush(stdout);
    }
    free(b.data);
    if (c) {
        fmi3Terminate(c);
        fmi3FreeInstance(c);
    }
    return 0;
}
