/* Many host threads on one FMU, for the tests: N threads wait at a barrier, then each
 * makes its first fmi2Instantiate at once (the first one in the process starts Python),
 * initializes, sets input VR_IN to X, takes STEPS steps of H and prints the Real
 * outputs VR_OUT... with 17 digits, one line per thread in thread order.  A serial run
 * (N = 1) must print the same line.
 *
 * usage: fmi2_threads DIR MODEL GUID N STEPS H VR_IN X VR_OUT...
 * Exit status 0 when every call returned fmi2OK, else 1 (the failing call is printed).
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_log.h"

static struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
} F;

static const char *guid;
static char uri[8192];
static int steps, n_out;
static double h, x_in;
static fmi2ValueReference vr_in, vr_out[32];
static pthread_barrier_t barrier;

typedef struct { int index; char line[2048]; int ok; } Job;

static void *run(void *arg) {
    Job *J = arg;
    fmi2CallbackFunctions cb = {log_message, calloc, free, NULL, NULL};
    char name[32];
    snprintf(name, sizeof name, "thread%d", J->index);
    pthread_barrier_wait(&barrier);
    fmi2Component c = F.instantiate(name, fmi2CoSimulation, guid, uri, &cb, fmi2False,
                                    fmi2False);
    if (!c) { snprintf(J->line, sizeof J->line, "fmi2Instantiate failed"); return NULL; }
    fmi2Real out[32];
    if (F.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK
        || F.enter(c) != fmi2OK || F.exit_(c) != fmi2OK
        || F.set_real(c, &vr_in, 1, &x_in) != fmi2OK) {
        snprintf(J->line, sizeof J->line, "initialization failed");
        F.free_instance(c);
        return NULL;
    }
    for (int k = 0; k < steps; k++)
        if (F.do_step(c, k * h, h, fmi2True) != fmi2OK) {
            snprintf(J->line, sizeof J->line, "fmi2DoStep %d failed", k);
            F.free_instance(c);
            return NULL;
        }
    if (F.get_real(c, vr_out, (size_t)n_out, out) != fmi2OK) {
        snprintf(J->line, sizeof J->line, "fmi2GetReal failed");
    } else {
        char *q = J->line;
        for (int i = 0; i < n_out; i++) q += sprintf(q, "%s%.17g", i ? " " : "", out[i]);
        J->ok = 1;
    }
    F.terminate(c);
    F.free_instance(c);
    return NULL;
}

#define LOAD(field, name) if (!(*(void **)&F.field = dlsym(lib, #name))) { \
    fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc < 10) {
        fprintf(stderr, "usage: fmi2_threads DIR MODEL GUID N STEPS H VR_IN X VR_OUT...\n");
        return 2;
    }
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    char *u = uri + sprintf(uri, "file://");
    for (const unsigned char *p = (const unsigned char *)argv[1]; *p; p++) {
        if ((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9')
            || strchr("/._-", *p))
            *u++ = (char)*p;
        else
            u += sprintf(u, "%%%02X", *p);
    }
    sprintf(u, "/resources");
    guid = argv[3];
    int n = atoi(argv[4]);
    steps = atoi(argv[5]);
    h = strtod(argv[6], NULL);
    vr_in = (fmi2ValueReference)strtoul(argv[7], NULL, 10);
    x_in = strtod(argv[8], NULL);
    n_out = argc - 9 > 32 ? 32 : argc - 9;
    for (int i = 0; i < n_out; i++) vr_out[i] = (fmi2ValueReference)strtoul(argv[9 + i], NULL, 10);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(instantiate, fmi2Instantiate) LOAD(setup, fmi2SetupExperiment)
    LOAD(enter, fmi2EnterInitializationMode) LOAD(exit_, fmi2ExitInitializationMode)
    LOAD(set_real, fmi2SetReal) LOAD(get_real, fmi2GetReal) LOAD(do_step, fmi2DoStep)
    LOAD(terminate, fmi2Terminate) LOAD(free_instance, fmi2FreeInstance)
    pthread_t *t = calloc((size_t)n, sizeof *t);
    Job *jobs = calloc((size_t)n, sizeof *jobs);
    pthread_barrier_init(&barrier, NULL, (unsigned)n);
    for (int i = 0; i < n; i++) {
        jobs[i].index = i;
        pthread_create(&t[i], NULL, run, &jobs[i]);
    }
    int ok = 1;
    for (int i = 0; i < n; i++) {
        pthread_join(t[i], NULL);
        printf("%s\n", jobs[i].line);
        ok &= jobs[i].ok;
    }
    free(t);
    free(jobs);
    return ok ? 0 : 1;
}
