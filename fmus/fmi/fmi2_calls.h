/* fmi2_calls.h: in which states each co-simulation call of the native layer is allowed,
 * for both editions: ONE table, ONE state machine.  FMI 2.0: the standard's section
 * 4.2.4; FMI 3.0: its sections 4.2 and 2.3 (Co-Simulation, with Event Mode when the host
 * instantiates with eventModeUsed).  Rows: B(fmi2 call, fmi3 call, states) for a call of
 * both editions, F2/F3 for a call of one.  doStep never returns fmi2Pending and never
 * returns early, so there are no states StepInProgress, StepCanceled or Intermediate
 * Update Mode; the FMUs have no structural parameters, so no Configuration Mode (its
 * calls are refused, fmi3native.c).  EventMode is reached by FMI 3.0 only; StepFailed
 * (after a doStep that returned Discard) is FMI 3.0's Step Mode after fmi3Discard, where
 * this layer allows no further doStep.  Any other call returns Error with "<call> is
 * not allowed in state <state>" and the instance enters Error; in Fatal every call
 * returns Fatal.  fmi2Instantiate, fmi3InstantiateCoSimulation, FreeInstance, GetVersion
 * and fmi2GetTypesPlatform are always allowed.  docs/fmi.md's tables of calls and states
 * are generated from this file (flexarm_fmi.build.calls_table). */
#ifndef FLEXARM_FMI2_CALLS_H
#define FLEXARM_FMI2_CALLS_H

#define S_ANY (Instantiated | InitializationMode | StepComplete | StepFailed | Terminated \
               | Error | EventMode)
#define S_SET (Instantiated | InitializationMode | StepComplete | EventMode)
#define S_GET (InitializationMode | StepComplete | StepFailed | Terminated | Error \
               | EventMode)
#define S_CLOCK (InitializationMode | EventMode)

#define FMI_CALLS(B, F2, F3) \
    B(fmi2SetDebugLogging, fmi3SetDebugLogging, S_ANY) \
    F2(fmi2SetupExperiment, Instantiated) \
    B(fmi2EnterInitializationMode, fmi3EnterInitializationMode, Instantiated) \
    B(fmi2ExitInitializationMode, fmi3ExitInitializationMode, InitializationMode) \
    F3(fmi3EnterEventMode, StepComplete) \
    F3(fmi3UpdateDiscreteStates, EventMode) \
    F3(fmi3EnterStepMode, EventMode) \
    F3(fmi3EnterConfigurationMode, Instantiated | StepComplete | EventMode) \
    F3(fmi3ExitConfigurationMode, 0) \
    B(fmi2Terminate, fmi3Terminate, StepComplete | StepFailed | Error | EventMode) \
    B(fmi2Reset, fmi3Reset, S_ANY) \
    B(fmi2GetReal, fmi3GetFloat64, S_GET) \
    B(fmi2GetInteger, fmi3GetInt32, S_GET) \
    B(fmi2GetBoolean, fmi3GetBoolean, S_GET) \
    B(fmi2GetString, fmi3GetString, S_GET) \
    F3(fmi3GetOtherType, S_GET) \
    B(fmi2SetReal, fmi3SetFloat64, S_SET) \
    B(fmi2SetInteger, fmi3SetInt32, S_SET) \
    B(fmi2SetBoolean, fmi3SetBoolean, S_SET) \
    B(fmi2SetString, fmi3SetString, S_SET) \
    F3(fmi3SetOtherType, S_SET) \
    B(fmi2DoStep, fmi3DoStep, StepComplete) \
    F2(fmi2CancelStep, S_ANY) \
    F2(fmi2GetStatus, StepComplete | StepFailed | Terminated) \
    F2(fmi2GetRealStatus, StepComplete | StepFailed | Terminated) \
    F2(fmi2GetIntegerStatus, StepComplete | StepFailed | Terminated) \
    F2(fmi2GetBooleanStatus, StepComplete | StepFailed | Terminated) \
    F2(fmi2GetStringStatus, StepComplete | StepFailed | Terminated) \
    F2(fmi2SetRealInputDerivatives, S_SET) \
    B(fmi2GetRealOutputDerivatives, fmi3GetOutputDerivatives, \
      StepComplete | StepFailed | Terminated | Error) \
    B(fmi2GetDirectionalDerivative, fmi3GetDirectionalDerivative, S_GET) \
    F3(fmi3GetAdjointDerivative, S_GET) \
    F3(fmi3GetNumberOfVariableDependencies, S_GET) \
    F3(fmi3GetVariableDependencies, S_GET) \
    F3(fmi3GetClock, EventMode) \
    F3(fmi3SetClock, EventMode) \
    F3(fmi3GetIntervalDecimal, S_CLOCK) \
    F3(fmi3GetIntervalFraction, S_CLOCK) \
    F3(fmi3GetShiftDecimal, S_CLOCK) \
    F3(fmi3GetShiftFraction, S_CLOCK) \
    F3(fmi3SetIntervalDecimal, S_CLOCK) \
    F3(fmi3SetIntervalFraction, S_CLOCK) \
    F3(fmi3SetShiftDecimal, S_CLOCK) \
    F3(fmi3SetShiftFraction, S_CLOCK) \
    B(fmi2GetFMUstate, fmi3GetFMUState, S_ANY) \
    B(fmi2SetFMUstate, fmi3SetFMUState, S_ANY) \
    B(fmi2FreeFMUstate, fmi3FreeFMUState, S_ANY) \
    B(fmi2SerializedFMUstateSize, fmi3SerializedFMUStateSize, S_ANY) \
    B(fmi2SerializeFMUstate, fmi3SerializeFMUState, S_ANY) \
    B(fmi2DeSerializeFMUstate, fmi3DeserializeFMUState, S_ANY)

#define FMI_MASK_B(f2, f3, mask) MASK_##f2 = (mask), MASK_##f3 = (mask),
#define FMI_MASK_1(fn, mask) MASK_##fn = (mask),
enum { FMI_CALLS(FMI_MASK_B, FMI_MASK_1, FMI_MASK_1) MASK_none = 0 };

/* the state check at the top of every entry point (c: the instance handle, I: the
 * instance); ALLOWED_AS names the call `call` (a string) and checks the states of row fn;
 * the status in the edition's type */
#if FLEXARM_FMI == 3
#define CALL_STATUS(s) ((fmi3Status)(s))
#else
#define CALL_STATUS(s) (s)
#endif
#define ALLOWED_AS(fn, call) do { \
    if (!c) return CALL_STATUS(fmi2Error); \
    I->interrupted = 0; \
    if (I->state == Fatal) return CALL_STATUS(fmi2Fatal); \
    if (!(I->state & MASK_##fn)) \
        return CALL_STATUS(fail(I, "%s is not allowed in state %s", call, \
                                state_name(I->state))); \
} while (0)
#define ALLOWED(fn) ALLOWED_AS(fn, #fn)

#endif
