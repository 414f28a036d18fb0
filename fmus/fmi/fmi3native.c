/* fmi3native.c: the FMI 3.0 co-simulation entry points of the flexarm FMUs' native layer.
 *
 * The same core as FMI 2.0 (fmi2native.c, fmi2_states.c, fmi2_python.c): one state
 * machine (fmi2_calls.h, where the FMI 3.0 calls have their rows), one Python slave,
 * one variable table.  What FMI 3.0 adds is done here:
 *
 * - Arrays: an FMI 3.0 variable is a run of the table's scalars (x[1], x[2], ... or
 *   x[i,j] row-major, flexarm_fmi.variables.fmi3_variables); its value reference is
 *   the table index of its first element and the slave's `dims` gives its element
 *   count.  A get or set expands the value references into the scalars and checks
 *   nValues against their total, then runs the core's get or set on them.
 * - Types: Float64, Int32, Boolean (the core's Real, Integer, Boolean); every other type
 *   is refused naming the variable's type.
 * - The controller's clock (FLEXARM_CLOCK_VR, when the build defines it): a periodic
 *   time-based input Clock of interval T_s (intervalVariability fixed: the interval is
 *   the parameter T_s, fmi3GetIntervalDecimal).  With eventModeUsed the host enters
 *   Event Mode at the ticks t_k = k T_s (fmi3DoStep reports eventHandlingNeeded when a
 *   step ends on a tick not yet taken) and fmi3UpdateDiscreteStates takes the sample
 *   there, whether the host activated the clock with fmi3SetClock or not (fmusim never
 *   does); samples strictly inside a step are taken in the step, as without Event Mode.
 *   Without eventModeUsed (fmpy's simulate_fmu, the orchestrator) doStep samples
 *   internally as in FMI 2.0.
 * - Early return is never used (earlyReturn = false); no intermediate update; no
 *   structural parameters (modes_per_link changes no array size: the outputs are the
 *   first two modes of each link), so Configuration Mode is refused.
 *
 * Build-time definitions: those of fmi2native.c, FLEXARM_FMI=3, FLEXARM_HAS_EVENT_MODE
 * (0/1), FLEXARM_CLOCK_VR and FLEXARM_CLOCK_INTERVAL_VR (the clock's value reference and
 * that of T_s; undefined: no clock).
 */
#include "fmi2_layer.h"

#if FLEXARM_FMI != 3
#error fmi3native.c is compiled with FLEXARM_FMI=3
#endif
#ifndef FLEXARM_HAS_EVENT_MODE
#define FLEXARM_HAS_EVENT_MODE 0
#endif

#define ST(s) ((fmi3Status)(s))
#define FLEX_STR_(x) #x
#define FLEX_STR(x) FLEX_STR_(x)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3SetDebugLogging);
    return ST(core_set_debug_logging(I, "fmi3SetDebugLogging", loggingOn, nCategories,
                                     categories));
}

/* ------------------------------------------------------------------ lifecycle */
static void log_early(fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                      const char *msg) {
    if (log) log(env, fmi3Error, "logStatusError", msg);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn;
    log_early(instanceEnvironment, logMessage, "fmi3InstantiateModelExchange: "
              FLEXARM_CLASS " supports co-simulation only (fmi3InstantiateCoSimulation)");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    log_early(instanceEnvironment, logMessage, "fmi3InstantiateScheduledExecution: "
              FLEXARM_CLASS " supports co-simulation only (fmi3InstantiateCoSimulation)");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)visible; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    Instance *I = instance_new(instanceName, loggingOn);
    if (!I) return NULL;
    I->logger3 = (void *)logMessage;
    I->env = instanceEnvironment;
    I->event_mode_used = eventModeUsed ? 1 : 0;
    if (instanceName && *instanceName && eventModeUsed && !FLEXARM_HAS_EVENT_MODE) {
        logf_(I, fmi2Error, "fmi3InstantiateCoSimulation: eventModeUsed = true, but %s "
              "has no Event Mode (hasEventMode = false: it has no clocks)", FLEXARM_CLASS);
        free_instance(I);
        return NULL;
    }
    if (instanceName && *instanceName && nRequiredIntermediateVariables > 0) {
        logf_(I, fmi2Error, "fmi3InstantiateCoSimulation: %zu required intermediate "
              "variables, but %s provides no intermediate update "
              "(providesIntermediateUpdate = false)", nRequiredIntermediateVariables,
              FLEXARM_CLASS);
        free_instance(I);
        return NULL;
    }
    if (!instance_start(I, "fmi3InstantiateCoSimulation", instantiationToken, resourcePath)) {
        free_instance(I);
        return NULL;
    }
    return I;
}

void fmi3FreeInstance(fmi3Instance c) { free_instance((Instance *)c); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Instance *I = (Instance *)c;
    (void)toleranceDefined; (void)tolerance;
    ALLOWED(fmi3EnterInitializationMode);
    fmi2Status s = core_setup(I, "fmi3EnterInitializationMode", startTime, stopTimeDefined,
                              stopTime);
    if (s >= fmi2Error) return ST(s);
    fmi2Status s2 = core_enter_initialization(I);
    return ST(s2 > s ? s2 : s);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3ExitInitializationMode);
    fmi2Status s = core_exit_initialization(I, I->event_mode_used ? EventMode : StepComplete);
    /* the clock's ticks are the native sampler's: without it (the compiled kernel off)
     * Event Mode could not take the samples it promises; said, not done silently */
    if (s <= fmi2Warning && I->event_mode_used && !(I->sampler && I->sampler->sample))
        return ST(fail(I, "fmi3ExitInitializationMode: eventModeUsed = true needs the "
                       "compiled control law for the clock's ticks, and this instance runs "
                       "without it (FLEXARM_KERNEL=python, or no kernel for this "
                       "platform): instantiate with eventModeUsed = false (the samples are "
                       "then taken inside fmi3DoStep)"));
    return ST(s);
}

fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3EnterEventMode);
    if (!I->event_mode_used)
        return ST(fail(I, "fmi3EnterEventMode: the instance was created with eventModeUsed = "
                       "false"));
    I->state = EventMode;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3EnterStepMode);
    I->clock_active = 0;
    I->state = StepComplete;
    return fmi3OK;
}

static void set_flag(fmi3Boolean *p, fmi3Boolean v) { if (p) *p = v; }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3UpdateDiscreteStates);
    set_flag(discreteStatesNeedUpdate, fmi3False);
    set_flag(terminateSimulation, fmi3False);
    set_flag(nominalsOfContinuousStatesChanged, fmi3False);
    set_flag(valuesOfContinuousStatesChanged, fmi3False);
    set_flag(nextEventTimeDefined, fmi3False);
    /* the clock's tick at the present time: taken once (the sample count says whether it
     * was), with the clock set active by the host or not */
    fmi2Status s = core_sample_at(I, "fmi3UpdateDiscreteStates");
    I->clock_active = 0;
    if (s >= fmi2Discard) return ST(s);
    const NativeSampler *S = I->sampler;
    if (S && S->sample && nextEventTime && nextEventTimeDefined) {
        *nextEventTime = ((const double *)(uintptr_t)S->state)[0] * S->T_s;
        *nextEventTimeDefined = fmi3True;
    }
    return ST(s);
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3EnterConfigurationMode);
    return ST(fail(I, "fmi3EnterConfigurationMode: %s has no structural parameters (its "
                   "array sizes are fixed: modes_per_link is a fixed parameter that changes "
                   "no array size)", FLEXARM_CLASS));
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3ExitConfigurationMode);
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3Terminate);
    return ST(core_terminate(I, "fmi3Terminate"));
}

fmi3Status fmi3Reset(fmi3Instance c) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3Reset);
    return ST(core_reset(I));
}

/* ------------------------------------------------------------------ values */
#define CLOCK_NAME "the sample clock"

/* the scalars of vr[] when they are a few (no allocation on the host's usual calls) */
#define FEW 64

/* vr[] expanded into the scalars of the table (*out, *n of them: `few` when they fit, FEW
 * entries, else malloc'ed), with nValues checked against their total; fmi2OK, or
 * fmi2Error after fail. */
static fmi2Status expand(Instance *I, const char *call, const fmi3ValueReference vr[],
                         size_t nvr, size_t nValues, const void *values,
                         fmi2ValueReference *few, fmi2ValueReference **out, size_t *n) {
    size_t total = 0;
    *out = few;
    *n = 0;
    if (nvr == 0 && nValues == 0) return fmi2OK;
    if (!vr || (nValues && !values))
        return fail(I, "%s: vr or values is NULL with nvr = %zu, nValues = %zu", call, nvr,
                    nValues);
    for (size_t i = 0; i < nvr; i++) {
#ifdef FLEXARM_CLOCK_VR
        if (vr[i] == FLEXARM_CLOCK_VR)
            return fail(I, "%s: value reference %u is " CLOCK_NAME " (a Clock: "
                        "fmi3SetClock, fmi3GetIntervalDecimal)", call, vr[i]);
#endif
        if (vr[i] == FLEXARM_TIME_VR)
            return fail(I, "%s: value reference %u is the independent variable time (a "
                        "Float64 that cannot be set)", call, vr[i]);
        if (vr[i] >= I->n_vars || I->dims[vr[i]] <= 0)
            return fail(I, "%s: unknown value reference %u", call, vr[i]);
        total += (size_t)I->dims[vr[i]];
    }
    if (total != nValues)
        return fail(I, "%s: nValues = %zu, but the %zu variables have %zu values (arrays "
                    "count all their elements)", call, nValues, nvr, total);
    fmi2ValueReference *s = total <= FEW ? few : malloc(total * sizeof *s);
    if (!s) return fail(I, "%s: out of memory", call);
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++)
        for (int32_t e = 0; e < I->dims[vr[i]]; e++) s[k++] = vr[i] + (fmi2ValueReference)e;
    *out = s;
    *n = total;
    return fmi2OK;
}

static fmi2Status get3(Instance *I, const char *call, const fmi3ValueReference vr[],
                       size_t nvr, void *values, size_t nValues, int t) {
    fmi2ValueReference *s, few[FEW];
    size_t n;
    if (t == T_REAL && vr && values)
        for (size_t i = 0; i < nvr; i++)
            if (vr[i] == FLEXARM_TIME_VR) {
                /* time among them: variable by variable (the time is I->time) */
                size_t at = 0;
                for (size_t j = 0; j < nvr; j++) {
                    size_t m = vr[j] == FLEXARM_TIME_VR ? 1
                             : vr[j] < I->n_vars && I->dims[vr[j]] > 0
                             ? (size_t)I->dims[vr[j]] : 0;
                    if (at + m > nValues) break;           /* expand reports it */
                    if (vr[j] == FLEXARM_TIME_VR) {
                        ((double *)values)[at] = I->time;
                    } else {
                        fmi2Status r = get3(I, call, vr + j, 1, (double *)values + at, m, t);
                        if (r != fmi2OK) return r;
                    }
                    at += m;
                }
                if (at == nValues && nValues) return fmi2OK;
                return fail(I, "%s: nValues = %zu does not match the %zu variables' values",
                            call, nValues, nvr);
            }
    if (expand(I, call, vr, nvr, nValues, values, few, &s, &n) != fmi2OK) return fmi2Error;
    fmi2Status r = core_get(I, call, s, n, values, t);
    if (s != few) free(s);
    return r;
}

static fmi2Status set3(Instance *I, const char *call, const fmi3ValueReference vr[],
                       size_t nvr, const void *values, size_t nValues, int t) {
    fmi2ValueReference *s, few[FEW];
    size_t n;
    if (expand(I, call, vr, nvr, nValues, values, few, &s, &n) != fmi2OK) return fmi2Error;
    fmi2Status r = core_set(I, call, s, n, values, t);
    if (s != few) free(s);
    return r;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3GetFloat64);
    return ST(get3(I, "fmi3GetFloat64", vr, nvr, values, nValues, T_REAL));
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nValues) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3GetInt32);
    return ST(get3(I, "fmi3GetInt32", vr, nvr, values, nValues, T_INTEGER));
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3SetFloat64);
    return ST(set3(I, "fmi3SetFloat64", vr, nvr, values, nValues, T_REAL));
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3SetInt32);
    return ST(set3(I, "fmi3SetInt32", vr, nvr, values, nValues, T_INTEGER));
}

/* fmi3Boolean is one byte: through an int32 buffer */
fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nValues) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3GetBoolean);
    int32_t *b = calloc(nValues ? nValues : 1, sizeof *b);
    if (!b) return ST(fail(I, "fmi3GetBoolean: out of memory"));
    fmi2Status r = get3(I, "fmi3GetBoolean", vr, nvr, values ? (void *)b : NULL, nValues,
                        T_BOOLEAN);
    if (r == fmi2OK)
        for (size_t i = 0; i < nValues; i++) values[i] = b[i] ? fmi3True : fmi3False;
    free(b);
    return ST(r);
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3SetBoolean);
    int32_t *b = calloc(nValues ? nValues : 1, sizeof *b);
    if (!b) return ST(fail(I, "fmi3SetBoolean: out of memory"));
    for (size_t i = 0; values && i < nValues; i++) b[i] = values[i] ? 1 : 0;
    fmi2Status r = set3(I, "fmi3SetBoolean", vr, nvr, values ? (const void *)b : NULL,
                        nValues, T_BOOLEAN);
    free(b);
    return ST(r);
}

/* a type this FMU has no variable of: the first value reference named */
static fmi2Status no_such_type(Instance *I, const char *call, const char *type,
                               const fmi3ValueReference vr[], size_t nvr) {
    if (nvr == 0) return fmi2OK;
    if (!vr) return fail(I, "%s: vr is NULL with nvr = %zu", call, nvr);
#ifdef FLEXARM_CLOCK_VR
    if (vr[0] == FLEXARM_CLOCK_VR)
        return fail(I, "%s: value reference %u is " CLOCK_NAME ", a Clock, not %s", call,
                    vr[0], type);
#endif
    if (vr[0] < I->n_vars && I->dims[vr[0]] > 0)
        return fail(I, "%s: %s (value reference %u) is a %s variable, not %s (this FMU "
                    "has no %s variables)", call, I->names[vr[0]], vr[0],
                    TYPE_NAMES[I->info[3 * vr[0]]], type, type);
    return fail(I, "%s: unknown value reference %u", call, vr[0]);
}

#define OTHER_GET(NAME, TYPE, CTYPE) \
fmi3Status fmi3Get##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                         CTYPE values[], size_t nValues) { \
    Instance *I = (Instance *)c; \
    (void)values; (void)nValues; \
    ALLOWED_AS(fmi3GetOtherType, "fmi3Get" #NAME); \
    return ST(no_such_type(I, "fmi3Get" #NAME, TYPE, vr, nvr)); \
}
#define OTHER_SET(NAME, TYPE, CTYPE) \
fmi3Status fmi3Set##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                         const CTYPE values[], size_t nValues) { \
    Instance *I = (Instance *)c; \
    (void)values; (void)nValues; \
    ALLOWED_AS(fmi3SetOtherType, "fmi3Set" #NAME); \
    return ST(no_such_type(I, "fmi3Set" #NAME, TYPE, vr, nvr)); \
}
#define OTHER(NAME, CTYPE) OTHER_GET(NAME, #NAME, CTYPE) OTHER_SET(NAME, #NAME, CTYPE)
OTHER(Float32, fmi3Float32)
OTHER(Int8, fmi3Int8)
OTHER(UInt8, fmi3UInt8)
OTHER(Int16, fmi3Int16)
OTHER(UInt16, fmi3UInt16)
OTHER(UInt32, fmi3UInt32)
OTHER(Int64, fmi3Int64)
OTHER(UInt64, fmi3UInt64)

fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         fmi3String values[], size_t nValues) {
    Instance *I = (Instance *)c;
    (void)values; (void)nValues;
    ALLOWED(fmi3GetString);
    return ST(no_such_type(I, "fmi3GetString", "String", vr, nvr));
}

fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3String values[], size_t nValues) {
    Instance *I = (Instance *)c;
    (void)values; (void)nValues;
    ALLOWED(fmi3SetString);
    return ST(no_such_type(I, "fmi3SetString", "String", vr, nvr));
}

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    Instance *I = (Instance *)c;
    (void)valueSizes; (void)values; (void)nValues;
    ALLOWED_AS(fmi3GetOtherType, "fmi3GetBinary");
    return ST(no_such_type(I, "fmi3GetBinary", "Binary", vr, nvr));
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[],
                         size_t nValues) {
    Instance *I = (Instance *)c;
    (void)valueSizes; (void)values; (void)nValues;
    ALLOWED_AS(fmi3SetOtherType, "fmi3SetBinary");
    return ST(no_such_type(I, "fmi3SetBinary", "Binary", vr, nvr));
}

/* ------------------------------------------------------------------ the clock */
/* every vr[] is the clock (else fmi2Error after fail) */
static fmi2Status clock_vrs(Instance *I, const char *call, const fmi3ValueReference vr[],
                            size_t nvr) {
    if (nvr && !vr) return fail(I, "%s: vr is NULL with nvr = %zu", call, nvr);
    for (size_t i = 0; i < nvr; i++) {
#ifdef FLEXARM_CLOCK_VR
        if (vr[i] == FLEXARM_CLOCK_VR) continue;
#endif
        if (vr[i] < I->n_vars && I->dims[vr[i]] > 0)
            return fail(I, "%s: %s (value reference %u) is not a Clock", call,
                        I->names[vr[i]], vr[i]);
        return fail(I, "%s: unknown value reference %u (%s)", call, vr[i],
#ifdef FLEXARM_CLOCK_VR
                    "the clock's is " FLEX_STR(FLEXARM_CLOCK_VR)
#else
                    "this FMU has no clocks"
#endif
                    );
    }
    return fmi2OK;
}
fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    Instance *I = (Instance *)c;
    (void)values;
    ALLOWED(fmi3GetClock);
    if (clock_vrs(I, "fmi3GetClock", vr, nvr) != fmi2OK) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    return ST(fail(I, "fmi3GetClock: " CLOCK_NAME " is an input Clock (time-based: the "
                   "host activates it with fmi3SetClock); fmi3GetClock is for output "
                   "Clocks"));
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    Instance *I = (Instance *)c;
    char b1[40];
    ALLOWED(fmi3SetClock);
    if (clock_vrs(I, "fmi3SetClock", vr, nvr) != fmi2OK) return fmi3Error;
    if (nvr && !values) return ST(fail(I, "fmi3SetClock: values is NULL"));
    for (size_t i = 0; i < nvr; i++) {
        if (!values[i])
            return ST(fail(I, "fmi3SetClock: " CLOCK_NAME " cannot be deactivated "
                           "(canBeDeactivated = false)"));
        const NativeSampler *S = I->sampler;
        double T_s = S && S->sample ? S->T_s : 0.0, k = T_s > 0 ? floor(I->time / T_s + 0.5)
                                                               : 0.0;
        if (!(T_s > 0) || fabs(I->time - k * T_s) > core_sample_tol(T_s, I->time))
            return ST(fail(I, "fmi3SetClock: " CLOCK_NAME " ticks at t_k = k T_s only; the "
                           "FMU's time %s is not one", repr(I->time, b1, sizeof b1)));
        I->clock_active = 1;
    }
    return fmi3OK;
}

#ifdef FLEXARM_CLOCK_INTERVAL_VR
static double interval(Instance *I) {
    return I->real[I->info[3 * FLEXARM_CLOCK_INTERVAL_VR + 2]];
}
#endif

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3GetIntervalDecimal);
    if (clock_vrs(I, "fmi3GetIntervalDecimal", vr, nvr) != fmi2OK) return fmi3Error;
    if (nvr && (!intervals || !qualifiers))
        return ST(fail(I, "fmi3GetIntervalDecimal: intervals or qualifiers is NULL"));
#ifdef FLEXARM_CLOCK_INTERVAL_VR
    for (size_t i = 0; i < nvr; i++) {
        intervals[i] = interval(I);                       /* T_s, fixed after init */
        qualifiers[i] = I->state == InitializationMode ? fmi3IntervalChanged
                                                        : fmi3IntervalUnchanged;
    }
#endif
    return fmi3OK;
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    Instance *I = (Instance *)c;
    (void)counters; (void)resolutions; (void)qualifiers;
    ALLOWED(fmi3GetIntervalFraction);
    if (clock_vrs(I, "fmi3GetIntervalFraction", vr, nvr) != fmi2OK) return fmi3Error;
    return ST(fail(I, "fmi3GetIntervalFraction: supportsFraction is false (use "
                   "fmi3GetIntervalDecimal)"));
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3GetShiftDecimal);
    if (clock_vrs(I, "fmi3GetShiftDecimal", vr, nvr) != fmi2OK) return fmi3Error;
    if (nvr && !shifts) return ST(fail(I, "fmi3GetShiftDecimal: shifts is NULL"));
#ifdef FLEXARM_CLOCK_INTERVAL_VR
    /* the first tick is the first k T_s at or after the start time */
    for (size_t i = 0; i < nvr; i++) {
        double T_s = interval(I), k0 = ceil(I->start_time / T_s - 1e-9);
        shifts[i] = k0 * T_s - I->start_time;
    }
#endif
    return fmi3OK;
}

fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    Instance *I = (Instance *)c;
    (void)counters; (void)resolutions;
    ALLOWED(fmi3GetShiftFraction);
    if (clock_vrs(I, "fmi3GetShiftFraction", vr, nvr) != fmi2OK) return fmi3Error;
    return ST(fail(I, "fmi3GetShiftFraction: supportsFraction is false (use "
                   "fmi3GetShiftDecimal)"));
}

#define NO_SET_INTERVAL(call) \
    ST(fail(I, call ": the interval of " CLOCK_NAME " is the parameter T_s (set T_s before " \
            "fmi3ExitInitializationMode; intervalVariability = fixed, no intervalDecimal)"))

fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    Instance *I = (Instance *)c;
    (void)intervals;
    ALLOWED(fmi3SetIntervalDecimal);
    if (clock_vrs(I, "fmi3SetIntervalDecimal", vr, nvr) != fmi2OK) return fmi3Error;
    return nvr ? NO_SET_INTERVAL("fmi3SetIntervalDecimal") : fmi3OK;
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    Instance *I = (Instance *)c;
    (void)counters; (void)resolutions;
    ALLOWED(fmi3SetIntervalFraction);
    if (clock_vrs(I, "fmi3SetIntervalFraction", vr, nvr) != fmi2OK) return fmi3Error;
    return nvr ? NO_SET_INTERVAL("fmi3SetIntervalFraction") : fmi3OK;
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    Instance *I = (Instance *)c;
    (void)shifts;
    ALLOWED(fmi3SetShiftDecimal);
    if (clock_vrs(I, "fmi3SetShiftDecimal", vr, nvr) != fmi2OK) return fmi3Error;
    return nvr ? ST(fail(I, "fmi3SetShiftDecimal: " CLOCK_NAME " ticks at k T_s (its shift "
                         "is not set by the host)")) : fmi3OK;
}

fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    Instance *I = (Instance *)c;
    (void)counters; (void)resolutions;
    ALLOWED(fmi3SetShiftFraction);
    if (clock_vrs(I, "fmi3SetShiftFraction", vr, nvr) != fmi2OK) return fmi3Error;
    return nvr ? ST(fail(I, "fmi3SetShiftFraction: supportsFraction is false")) : fmi3OK;
}

/* ------------------------------------------------------------------ stepping */
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Instance *I = (Instance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    set_flag(eventHandlingNeeded, fmi3False);
    set_flag(terminateSimulation, fmi3False);
    set_flag(earlyReturn, fmi3False);                 /* never returns early */
    ALLOWED(fmi3DoStep);
    fmi2Status s = core_do_step(I, "fmi3DoStep", currentCommunicationPoint,
                                communicationStepSize);
    if (lastSuccessfulTime) *lastSuccessfulTime = I->time;
    /* a step that ends on a tick of the clock asks for Event Mode to take it there */
    if (s <= fmi2Warning && I->event_mode_used && core_sample_due(I, I->time))
        set_flag(eventHandlingNeeded, fmi3True);
    return ST(s);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    Instance *I = (Instance *)c;
    (void)vr; (void)orders; (void)values; (void)nValues;
    ALLOWED(fmi3GetOutputDerivatives);
    if (nvr == 0) return fmi3OK;
    return ST(fail(I, "fmi3GetOutputDerivatives: maxOutputDerivativeOrder is 0"));
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity) {
    Instance *I = (Instance *)c;
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    ALLOWED(fmi3GetDirectionalDerivative);
    return ST(fail(I, "fmi3GetDirectionalDerivative: providesDirectionalDerivatives is "
                   "false"));
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    Instance *I = (Instance *)c;
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    ALLOWED(fmi3GetAdjointDerivative);
    return ST(fail(I, "fmi3GetAdjointDerivative: providesAdjointDerivatives is false"));
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr,
                                               size_t *nDependencies) {
    Instance *I = (Instance *)c;
    (void)vr; (void)nDependencies;
    ALLOWED(fmi3GetNumberOfVariableDependencies);
    return ST(fail(I, "fmi3GetNumberOfVariableDependencies: the model description declares "
                   "no dependencies (providesPerElementDependencies is false)"));
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    Instance *I = (Instance *)c;
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    ALLOWED(fmi3GetVariableDependencies);
    return ST(fail(I, "fmi3GetVariableDependencies: the model description declares no "
                   "dependencies (providesPerElementDependencies is false)"));
}

/* ------------------------------------------------------------------ FMU states */
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3GetFMUState);
    return ST(core_get_state(I, "fmi3GetFMUState", FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3SetFMUState);
    return ST(core_set_state(I, "fmi3SetFMUState", FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3FreeFMUState);
    return ST(core_free_state(I, "fmi3FreeFMUState", FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t *size) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3SerializedFMUStateSize);
    return ST(core_state_size(I, "fmi3SerializedFMUStateSize", FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3SerializeFMUState);
    return ST(core_serialize(I, "fmi3SerializeFMUState", FMUState, (char *)serializedState,
                             size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    Instance *I = (Instance *)c;
    ALLOWED(fmi3DeserializeFMUState);
    return ST(core_deserialize(I, "fmi3DeserializeFMUState", (const char *)serializedState,
                               size, FMUState));
}

/* ------------------------------------------------------------------ not co-simulation */
/* Model Exchange's and Scheduled Execution's calls: no instance of this FMU has them */
#define CS_ONLY(call) do { \
    Instance *I = (Instance *)c; \
    if (!I) return fmi3Error; \
    if (I->state == Fatal) return fmi3Fatal; \
    return ST(fail(I, call ": %s supports co-simulation only", FLEXARM_CLASS)); \
} while (0)

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    CS_ONLY("fmi3EnterContinuousTimeMode");
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    CS_ONLY("fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    (void)time;
    CS_ONLY("fmi3SetTime");
}
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    CS_ONLY("fmi3SetContinuousStates");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    CS_ONLY("fmi3GetContinuousStateDerivatives");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    CS_ONLY("fmi3GetEventIndicators");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    CS_ONLY("fmi3GetContinuousStates");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    CS_ONLY("fmi3GetNominalsOfContinuousStates");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nEventIndicators) {
    (void)nEventIndicators;
    CS_ONLY("fmi3GetNumberOfEventIndicators");
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nContinuousStates) {
    (void)nContinuousStates;
    CS_ONLY("fmi3GetNumberOfContinuousStates");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    CS_ONLY("fmi3EvaluateDiscreteStates");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    CS_ONLY("fmi3ActivateModelPartition");
}
