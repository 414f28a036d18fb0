/* A minimal FMI 2.0 co-simulation host in C (dlopen, no Python, no LD_PRELOAD), for the
 * tests: it runs a script of FMI calls read from standard input, one command a line,
 * and prints one line per command: the command's name, the status it returned and, for
 * getters, the values (17 significant digits).  The same script language is run
 * through fmpy by tests/fmi_script.py, so every misuse case is checked in both hosts.
 *
 * usage: fmi2_host DIR MODEL GUID < script
 *   DIR: the extracted FMU; MODEL: model identifier; GUID: the GUID to instantiate with.
 *
 * commands:
 *   inst | inst_me | inst_guid G   instantiate (co-simulation | model exchange | GUID G)
 *   inst_uri URI                   instantiate with fmuResourceLocation URI
 *   setup T | enter | exit | term | reset | free
 *   step T H                       fmi2DoStep(T, H); T, H may be nan, inf, -inf
 *   setr VR X | seti VR N | setb VR B | getr VR... | geti VR... | getb VR...
 *   gets | sets | frees            fmi2Get/Set/FreeFMUstate on the one state slot
 *   frees_stale                    fmi2FreeFMUstate again on the pointer freed last
 *   sets_bogus | frees_bogus       with a pointer the FMU never gave out
 *   ser | deser                    serialize the slot into the buffer / deserialize it
 *   mangle flip|truncate|empty|garbage|grow   damage the buffer (host_buffer.h)
 *   mangle forge_f64|forge_i32 OFFSET X   write X (float64 | int32) at byte OFFSET of the
 *                                  buffer and fix its checksum (a forged state)
 *   save PATH | load PATH          write the buffer to a file / read it from one
 *   rstatus                        fmi2GetRealStatus(fmi2LastSuccessfulTime)
 *   setenv NAME VALUE | unsetenv NAME   change the process's environment
 *   case NAME                      start the next case of a batch: terminate and free a
 *                                  live instance (as at the end of a script), forget the
 *                                  state slot and the buffer; prints "case 0 NAME" and
 *                                  marks "--- case NAME" in the log, so that a batch's
 *                                  output and log split by case
 * Status -1 means "no instance" (fmi2Instantiate returned NULL).
 * Exit status 0 unless the host itself fails; the process returns from main normally.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_buffer.h"
#include "host_log.h"

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc < 4) { fprintf(stderr, "usage: fmi2_host DIR MODEL GUID < script\n"); return 1; }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    char path[4096], uri[8192], *u = uri;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    /* a file URI, every byte outside [A-Za-z0-9/._-] percent-encoded */
    u += sprintf(u, "file://");
    for (const unsigned char *p = (const unsigned char *)dir; *p; p++) {
        if ((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9')
            || strchr("/._-", *p))
            *u++ = (char)*p;
        else
            u += sprintf(u, "%%%02X", *p);
    }
    sprintf(u, "/resources");
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2GetReal)
    LOAD(fmi2SetInteger) LOAD(fmi2GetInteger) LOAD(fmi2SetBoolean) LOAD(fmi2GetBoolean)
    LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2Reset) LOAD(fmi2FreeInstance)
    LOAD(fmi2GetFMUstate) LOAD(fmi2SetFMUstate) LOAD(fmi2FreeFMUstate)
    LOAD(fmi2SerializedFMUstateSize) LOAD(fmi2SerializeFMUstate)
    LOAD(fmi2DeSerializeFMUstate) LOAD(fmi2GetRealStatus)

    fmi2CallbackFunctions cb = {log_message, calloc, free, NULL, NULL};
    fmi2Component c = NULL;
    fmi2FMUstate state = NULL, stale = NULL;
    int bogus = 0;
    Buffer b = {NULL, 0};            /* the serialized state (host_buffer.h) */
    char line[4096];
    while (fgets(line, sizeof line, stdin)) {
        char *argv2[64];
        int n = 0;
        for (char *t = strtok(line, " \t\r\n"); t && n < 64; t = strtok(NULL, " \t\r\n"))
            argv2[n++] = t;
        if (n == 0) continue;
        const char *cmd = argv2[0];
        int s = -1;
        char values[2048] = "";
        if (!strcmp(cmd, "inst") || !strcmp(cmd, "inst_me") || !strcmp(cmd, "inst_guid")
            || !strcmp(cmd, "inst_uri")) {
            c = fmi2Instantiate("c_host", strcmp(cmd, "inst_me") ? fmi2CoSimulation
                                : fmi2ModelExchange, !strcmp(cmd, "inst_guid") && n > 1
                                ? argv2[1] : guid, !strcmp(cmd, "inst_uri") && n > 1
                                ? argv2[1] : uri, &cb, fmi2False, fmi2True);
            s = c ? 0 : 3;
        } else if (!strcmp(cmd, "case")) {
            if (c) {
                fmi2Terminate(c);
                fmi2FreeInstance(c);
                c = NULL;
            }
            state = stale = NULL;
            free(b.data);
            b.data = NULL;
            b.n = 0;
            snprintf(values, sizeof values, " %s", n > 1 ? argv2[1] : "");
            fprintf(stderr, "--- case%s\n", values);
            fflush(stderr);
            s = 0;
        } else if (!strcmp(cmd, "setenv") && n > 2) {
            s = setenv(argv2[1], argv2[2], 1) ? 3 : 0;
        } else if (!strcmp(cmd, "unsetenv") && n > 1) {
            s = unsetenv(argv2[1]) ? 3 : 0;
        } else if (!c && strcmp(cmd, "load") && strcmp(cmd, "mangle")) {
            s = -1;
        } else if (!strcmp(cmd, "setup")) {
            s = fmi2SetupExperiment(c, fmi2False, 0.0, num(argv2[1]), fmi2False, 0.0);
        } else if (!strcmp(cmd, "enter")) {
            s = fmi2EnterInitializationMode(c);
        } else if (!strcmp(cmd, "exit")) {
            s = fmi2ExitInitializationMode(c);
        } else if (!strcmp(cmd, "term")) {
            s = fmi2Terminate(c);
        } else if (!strcmp(cmd, "reset")) {
            s = fmi2Reset(c);
        } else if (!strcmp(cmd, "free")) {
            fmi2FreeInstance(c);
            c = NULL;
            s = 0;
        } else if (!strcmp(cmd, "step")) {
            s = fmi2DoStep(c, num(argv2[1]), num(argv2[2]), fmi2True);
        } else if (!strcmp(cmd, "setr")) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv2[1], NULL, 10);
            fmi2Real v = num(argv2[2]);
            s = fmi2SetReal(c, &vr, 1, &v);
        } else if (!strcmp(cmd, "seti") || !strcmp(cmd, "setb")) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv2[1], NULL, 10);
            fmi2Integer v = atoi(argv2[2]);
            s = cmd[3] == 'i' ? fmi2SetInteger(c, &vr, 1, &v) : fmi2SetBoolean(c, &vr, 1, &v);
        } else if (!strcmp(cmd, "getr") || !strcmp(cmd, "geti") || !strcmp(cmd, "getb")) {
            fmi2ValueReference vr[64];
            fmi2Real r[64];
            fmi2Integer iv[64];
            int m = n - 1;
            for (int k = 0; k < m; k++) vr[k] = (fmi2ValueReference)strtoul(argv2[k + 1], NULL, 10);
            s = cmd[3] == 'r' ? fmi2GetReal(c, vr, m, r)
              : cmd[3] == 'i' ? fmi2GetInteger(c, vr, m, iv) : fmi2GetBoolean(c, vr, m, iv);
            if (s <= fmi2Warning) {
                char *q = values;
                for (int k = 0; k < m; k++)
                    q += cmd[3] == 'r' ? sprintf(q, " %.17g", r[k]) : sprintf(q, " %d", iv[k]);
            }
        } else if (!strcmp(cmd, "gets")) {
            s = fmi2GetFMUstate(c, &state);
        } else if (!strcmp(cmd, "sets")) {
            s = fmi2SetFMUstate(c, state);
        } else if (!strcmp(cmd, "frees")) {
            stale = state;
            s = fmi2FreeFMUstate(c, &state);
        } else if (!strcmp(cmd, "frees_stale")) {
            fmi2FMUstate copy = stale;             /* the pointer freed before */
            s = fmi2FreeFMUstate(c, &copy);
        } else if (!strcmp(cmd, "sets_bogus")) {
            s = fmi2SetFMUstate(c, (fmi2FMUstate)&bogus);
        } else if (!strcmp(cmd, "frees_bogus")) {
            fmi2FMUstate p = (fmi2FMUstate)&bogus;
            s = fmi2FreeFMUstate(c, &p);
        } else if (!strcmp(cmd, "ser")) {
            size_t size = 0;
            s = fmi2SerializedFMUstateSize(c, state, &size);
            if (s == fmi2OK) {
                free(b.data);
                b.data = malloc(size ? size : 1);
                b.n = size;
                s = fmi2SerializeFMUstate(c, state, b.data, b.n);
            }
        } else if (!strcmp(cmd, "deser")) {
            s = fmi2DeSerializeFMUstate(c, b.data, b.n, &state);
        } else if (is_buffer_command(cmd)) {
            s = buffer_command(&b, n, argv2);
        } else if (!strcmp(cmd, "rstatus")) {
            fmi2Real t = 0;
            s = fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &t);
            if (s == fmi2OK) sprintf(values, " %.17g", t);
        } else {
            fprintf(stderr, "unknown command %s\n", cmd);
            return 1;
        }
        printf("%s %d%s\n", cmd, s, values);
        fflush(stdout);
    }
    free(b.data);
    if (c) {
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    return 0;
}
