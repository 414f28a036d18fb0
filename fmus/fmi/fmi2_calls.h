/* fmi2_calls.h: in which states each FMI 2.0 co-simulation call of the native layer is
 * allowed (the FMI 2.0 standard, section 4.2.4; fmi2DoStep never returns fmi2Pending, so
 * there are no states StepInProgress and StepCanceled).  Any other call returns
 * fmi2Error with "<call> is not allowed in state <state>" and the instance enters Error;
 * in Fatal every call returns fmi2Fatal.  fmi2Instantiate, fmi2FreeInstance,
 * fmi2GetVersion and fmi2GetTypesPlatform are always allowed.  docs/fmi.md's table of
 * calls and states is generated from this file (flexarm_fmi.build.calls_table). */
#ifndef FLEXARM_FMI2_CALLS_H
#define FLEXARM_FMI2_CALLS_H

#define S_ANY (Instantiated | InitializationMode | StepComplete | StepFailed | Terminated \
               | Error)
#define S_SET (Instantiated | InitializationMode | StepComplete)
#define S_GET (InitializationMode | StepComplete | StepFailed | Terminated | Error)

#define FMI2_CALLS(X) \
    X(fmi2SetDebugLogging, S_ANY) \
    X(fmi2SetupExperiment, Instantiated) \
    X(fmi2EnterInitializationMode, Instantiated) \
    X(fmi2ExitInitializationMode, InitializationMode) \
    X(fmi2Terminate, StepComplete | StepFailed | Error) \
    X(fmi2Reset, S_ANY) \
    X(fmi2GetReal, S_GET) \
    X(fmi2GetInteger, S_GET) \
    X(fmi2GetBoolean, S_GET) \
    X(fmi2GetString, S_GET) \
    X(fmi2SetReal, S_SET) \
    X(fmi2SetInteger, S_SET) \
    X(fmi2SetBoolean, S_SET) \
    X(fmi2SetString, S_SET) \
    X(fmi2DoStep, StepComplete) \
    X(fmi2CancelStep, S_ANY) \
    X(fmi2GetStatus, StepComplete | StepFailed | Terminated) \
    X(fmi2GetRealStatus, StepComplete | StepFailed | Terminated) \
    X(fmi2GetIntegerStatus, StepComplete | StepFailed | Terminated) \
    X(fmi2GetBooleanStatus, StepComplete | StepFailed | Terminated) \
    X(fmi2GetStringStatus, StepComplete | StepFailed | Terminated) \
    X(fmi2SetRealInputDerivatives, S_SET) \
    X(fmi2GetRealOutputDerivatives, StepComplete | StepFailed | Terminated | Error) \
    X(fmi2GetDirectionalDerivative, S_GET) \
    X(fmi2GetFMUstate, S_ANY) \
    X(fmi2SetFMUstate, S_ANY) \
    X(fmi2FreeFMUstate, S_ANY) \
    X(fmi2SerializedFMUstateSize, S_ANY) \
    X(fmi2SerializeFMUstate, S_ANY) \
    X(fmi2DeSerializeFMUstate, S_ANY)

#define FMI2_MASK(fn, mask) MASK_##fn = (mask),
enum { FMI2_CALLS(FMI2_MASK) MASK_none = 0 };

/* the state check at the top of every call (c: the fmi2Component, I: the instance) */
#define ALLOWED(fn) do { \
    if (!c) return fmi2Error; \
    I->interrupted = 0; \
    if (I->state == Fatal) return fmi2Fatal; \
    if (!(I->state & MASK_##fn)) \
        return fail(I, "%s is not allowed in state %s", #fn, state_name(I->state)); \
} while (0)

#endif
