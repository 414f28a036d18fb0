/* A minimal FMI 2.0 co-simulation host in C, for tests/test_c_host.py: shows that a
 * non-Python host runs the flexarm FMUs with the environment printed by
 * `python -m orchestrator fmu-env` (libpython preloaded, PYTHONHOME, PYTHONPATH).
 *
 * usage: fmi2_host DIR MODEL GUID H N VR_IN=VALUE ... -- VR_OUT ...
 *   DIR: the extracted FMU; MODEL: model identifier; H: step [s]; N: number of steps.
 * Prints the outputs after the last step, one per line, with 17 significant digits.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env; (void)category;
    if (status < fmi2Warning) return;
    fprintf(stderr, "[%s %d] ", name, (int)status);
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

#define LOAD(T, name) T name = (T)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }
#define CHECK(call) do { fmi2Status s_ = (call); if (s_ > fmi2Warning) { \
    fprintf(stderr, "%s failed with status %d\n", #call, (int)s_); return 3; } } while (0)

int main(int argc, char **argv) {
    if (argc < 7) { fprintf(stderr, "usage: see the source\n"); return 1; }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    double h = atof(argv[4]);
    int n = atoi(argv[5]);
    char path[4096], uri[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi2InstantiateTYPE *, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE *, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE *, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE *, fmi2ExitInitializationMode)
    LOAD(fmi2SetRealTYPE *, fmi2SetReal)
    LOAD(fmi2GetRealTYPE *, fmi2GetReal)
    LOAD(fmi2DoStepTYPE *, fmi2DoStep)
    LOAD(fmi2TerminateTYPE *, fmi2Terminate)
    LOAD(fmi2FreeInstanceTYPE *, fmi2FreeInstance)

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, guid, uri, &cb,
                                      fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(fmi2EnterInitializationMode(c));
    CHECK(fmi2ExitInitializationMode(c));

    int i = 6;
    for (; i < argc && strcmp(argv[i], "--") != 0; i++) {
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
        fmi2Real v = atof(strchr(argv[i], '=') + 1);
        CHECK(fmi2SetReal(c, &vr, 1, &v));
    }
    for (int k = 0; k < n; k++) CHECK(fmi2DoStep(c, k * h, h, fmi2True));
    for (i++; i < argc; i++) {
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
        fmi2Real v;
        CHECK(fmi2GetReal(c, &vr, 1, &v));
        printf("%.17g\n", v);
    }
    fflush(stdout);
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    /* pythonfmu 0.7 finalizes its embedded interpreter from a library destructor at
     * process exit, which crashes now and then (SIGSEGV after fmi2FreeInstance, the
     * results already complete).  Leave without running library destructors. */
    _exit(0);
}
