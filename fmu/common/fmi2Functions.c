/* FMI 2.0 API (Model Exchange and Co-Simulation in one binary) over common/model.c. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

#define COMP ((ModelInstance *)c)

/* every function: reject a NULL instance, then check the calling sequence */
#define BEGIN(name, mask)                                   \
    if (!c) return fmi2Error;                               \
    if (!allowedIn(COMP, #name, (unsigned)(mask))) return fmi2Error;

#define ANY_STATE (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode | Terminated | ErrorState)
#define GET_STATES (InitializationMode | EventMode | ContinuousTimeMode | StepMode | Terminated | ErrorState)
#define SET_STATES (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode)

static void logMessage2(void *instance, Status status, const char *category, const char *message) {
    ModelInstance *comp = instance;
    const fmi2CallbackFunctions *cb = comp->logger;
    if (cb && cb->logger)
        cb->logger(comp->componentEnvironment, comp->instanceName, (fmi2Status)status, category, message);
}

/* FMI 2 passes the callbacks by pointer that must stay valid: keep our own copy per instance */
typedef struct {
    ModelInstance *comp;
    fmi2CallbackFunctions cb;
} Wrapper;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN(fmi2SetDebugLogging, ANY_STATE)
    return (fmi2Status)setDebugLogging(COMP, loggingOn, nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)visible;
    fmi2CallbackFunctions *cb = calloc(1, sizeof(fmi2CallbackFunctions));
    if (!cb) return NULL;
    if (functions) *cb = *functions;
    InterfaceType type = fmuType == fmi2CoSimulation ? CoSimulation : ModelExchange;
    ModelInstance *comp = createModelInstance(instanceName, fmuGUID, fmuResourceLocation, type, FMIVersion2,
                                              cb, logMessage2, cb->componentEnvironment, loggingOn);
    if (!comp) {
        free(cb);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        logError(comp, "fmi2Instantiate: fmuType = %d is neither fmi2ModelExchange (0) nor fmi2CoSimulation (1).",
                 (int)fmuType);
        freeModelInstance(comp);
        free(cb);
        return NULL;
    }
    return comp;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    void *cb = COMP->logger;
    freeModelInstance(COMP);
    free(cb);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN(fmi2SetupExperiment, Instantiated)
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime))
        return (fmi2Status)logError(COMP, "fmi2SetupExperiment: startTime = %g is not finite.", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return (fmi2Status)logError(COMP, "fmi2SetupExperiment: stopTime = %g must be >= startTime = %g.",
                                    stopTime, startTime);
    COMP->s.time = startTime;
    COMP->startTime = startTime;
    COMP->stopTimeDefined = stopTimeDefined;
    COMP->stopTime = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN(fmi2EnterInitializationMode, Instantiated)
    return (fmi2Status)enterInitialization(COMP);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN(fmi2ExitInitializationMode, InitializationMode)
    return (fmi2Status)exitInitialization(COMP);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN(fmi2Terminate, EventMode | ContinuousTimeMode | StepMode)
    COMP->s.state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN(fmi2Reset, ANY_STATE)
    memset(&COMP->s, 0, sizeof(COMP->s));
    COMP->s.state = Instantiated;
    COMP->s.time = 0.0;
    COMP->s.isDirtyValues = true;
    COMP->stopTimeDefined = false;
    setStartValues(COMP);
    return fmi2OK;
}

/* ---- getters and setters ---------------------------------------------------------- */

#define CHECK_ARRAYS(name)                                                                        \
    if (nvr > 0 && (!vr || !value))                                                               \
        return (fmi2Status)logError(COMP, #name ": vr or value is NULL but nvr = %zu.", nvr);

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    BEGIN(fmi2GetReal, GET_STATES)
    CHECK_ARRAYS(fmi2GetReal)
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] == 0) /* FMI 2 has no time variable */
            return (fmi2Status)logError(COMP, "fmi2GetReal: invalid value reference 0 (time is not a variable in FMI 2).");
        Status st = getReal(COMP, vr[i], &value[i]);
        if (st > Warning) return (fmi2Status)st;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    BEGIN(fmi2GetInteger, GET_STATES)
    CHECK_ARRAYS(fmi2GetInteger)
    for (size_t i = 0; i < nvr; ++i) {
        int32_t v = 0;
        Status st = getInt(COMP, "GetInteger", vr[i], TYPE_BIT(TYPE_INT) | TYPE_BIT(TYPE_ENUM), &v);
        if (st > Warning) return (fmi2Status)st;
        value[i] = v;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    BEGIN(fmi2GetBoolean, GET_STATES)
    CHECK_ARRAYS(fmi2GetBoolean)
    for (size_t i = 0; i < nvr; ++i) {
        int32_t v = 0;
        Status st = getInt(COMP, "GetBoolean", vr[i], TYPE_BIT(TYPE_BOOL), &v);
        if (st > Warning) return (fmi2Status)st;
        value[i] = v ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    BEGIN(fmi2GetString, GET_STATES)
    (void)value;
    if (nvr == 0) return fmi2OK;
    if (!vr) return (fmi2Status)logError(COMP, "fmi2GetString: vr is NULL.");
    return (fmi2Status)logError(COMP, "fmi2GetString: invalid value reference %u (the model has no String variables).", vr[0]);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    BEGIN(fmi2SetReal, SET_STATES)
    CHECK_ARRAYS(fmi2SetReal)
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] == 0)
            return (fmi2Status)logError(COMP, "fmi2SetReal: invalid value reference 0 (time is not a variable in FMI 2).");
        Status st = setReal(COMP, vr[i], value[i]);
        if (st > Warning) return (fmi2Status)st;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    BEGIN(fmi2SetInteger, SET_STATES)
    CHECK_ARRAYS(fmi2SetInteger)
    for (size_t i = 0; i < nvr; ++i) {
        Status st = setInt(COMP, "SetInteger", vr[i], TYPE_BIT(TYPE_INT) | TYPE_BIT(TYPE_ENUM), value[i]);
        if (st > Warning) return (fmi2Status)st;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    BEGIN(fmi2SetBoolean, SET_STATES)
    CHECK_ARRAYS(fmi2SetBoolean)
    for (size_t i = 0; i < nvr; ++i) {
        Status st = setInt(COMP, "SetBoolean", vr[i], TYPE_BIT(TYPE_BOOL), value[i] != fmi2False);
        if (st > Warning) return (fmi2Status)st;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    BEGIN(fmi2SetString, SET_STATES)
    (void)value;
    if (nvr == 0) return fmi2OK;
    if (!vr) return (fmi2Status)logError(COMP, "fmi2SetString: vr is NULL.");
    return (fmi2Status)logError(COMP, "fmi2SetString: invalid value reference %u (the model has no String variables).", vr[0]);
}

/* ---- FMU state -------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN(fmi2GetFMUstate, ANY_STATE)
    if (!FMUstate) return (fmi2Status)logError(COMP, "fmi2GetFMUstate: FMUstate is NULL.");
    Snapshot *snap = getSnapshot(COMP);
    if (!snap) return fmi2Error;
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    BEGIN(fmi2SetFMUstate, ANY_STATE)
    return (fmi2Status)setSnapshot(COMP, FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN(fmi2FreeFMUstate, ANY_STATE)
    if (!FMUstate) return (fmi2Status)logError(COMP, "fmi2FreeFMUstate: FMUstate is NULL.");
    free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    BEGIN(fmi2SerializedFMUstateSize, ANY_STATE)
    if (!FMUstate || !size) return (fmi2Status)logError(COMP, "fmi2SerializedFMUstateSize: NULL argument.");
    *size = sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    BEGIN(fmi2SerializeFMUstate, ANY_STATE)
    if (!FMUstate || !serializedState) return (fmi2Status)logError(COMP, "fmi2SerializeFMUstate: NULL argument.");
    if (size < sizeof(Snapshot))
        return (fmi2Status)logError(COMP, "fmi2SerializeFMUstate: size = %zu is smaller than the state (%zu bytes).",
                                    size, sizeof(Snapshot));
    memcpy(serializedState, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    BEGIN(fmi2DeSerializeFMUstate, ANY_STATE)
    Snapshot *snap = NULL;
    Status st = deserializeSnapshot(COMP, serializedState, size, &snap);
    if (st != OK) return (fmi2Status)st;
    if (!FMUstate) {
        free(snap);
        return (fmi2Status)logError(COMP, "fmi2DeSerializeFMUstate: FMUstate is NULL.");
    }
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    BEGIN(fmi2GetDirectionalDerivative, InitializationMode | EventMode | ContinuousTimeMode | StepMode)
    return (fmi2Status)commonDirectionalDerivative(COMP, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown,
                                                   dvUnknown);
}

/* ---- Model Exchange ------------------------------------------------------------------ */

#define ME_ONLY(name)                                                                            \
    if (COMP->type != ModelExchange)                                                             \
        return (fmi2Status)logError(COMP, #name " is a Model Exchange function; the instance is Co-Simulation.");

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN(fmi2EnterEventMode, EventMode | ContinuousTimeMode)
    ME_ONLY(fmi2EnterEventMode)
    COMP->s.state = EventMode;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    BEGIN(fmi2NewDiscreteStates, EventMode)
    ME_ONLY(fmi2NewDiscreteStates)
    if (!eventInfo) return (fmi2Status)logError(COMP, "fmi2NewDiscreteStates: eventInfo is NULL.");
    Status st = commonUpdateDiscreteStates(COMP);
    eventInfo->newDiscreteStatesNeeded = COMP->s.newDiscreteStatesNeeded;
    eventInfo->terminateSimulation = COMP->s.terminateSimulation;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = COMP->s.valuesOfContinuousStatesChanged;
    eventInfo->nextEventTimeDefined = COMP->s.nextEventTimeDefined;
    eventInfo->nextEventTime = COMP->s.nextEventTime;
    return (fmi2Status)st;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    BEGIN(fmi2EnterContinuousTimeMode, EventMode)
    ME_ONLY(fmi2EnterContinuousTimeMode)
    COMP->s.state = ContinuousTimeMode;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    BEGIN(fmi2CompletedIntegratorStep, ContinuousTimeMode)
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation)
        return (fmi2Status)logError(COMP, "fmi2CompletedIntegratorStep: NULL output argument.");
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return (fmi2Status)completedIntegratorStep(COMP);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN(fmi2SetTime, Instantiated | InitializationMode | EventMode | ContinuousTimeMode)
    ME_ONLY(fmi2SetTime)
    return (fmi2Status)commonSetTime(COMP, time);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN(fmi2SetContinuousStates, ContinuousTimeMode)
    ME_ONLY(fmi2SetContinuousStates)
    return (fmi2Status)commonSetContinuousStates(COMP, x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    BEGIN(fmi2GetDerivatives, InitializationMode | EventMode | ContinuousTimeMode | Terminated | ErrorState)
    ME_ONLY(fmi2GetDerivatives)
    return (fmi2Status)commonGetDerivatives(COMP, derivatives, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    BEGIN(fmi2GetEventIndicators, InitializationMode | EventMode | ContinuousTimeMode | Terminated | ErrorState)
    ME_ONLY(fmi2GetEventIndicators)
    return (fmi2Status)commonGetEventIndicators(COMP, eventIndicators, ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN(fmi2GetContinuousStates, InitializationMode | EventMode | ContinuousTimeMode | Terminated | ErrorState)
    ME_ONLY(fmi2GetContinuousStates)
    return (fmi2Status)commonGetContinuousStates(COMP, x, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    BEGIN(fmi2GetNominalsOfContinuousStates, Instantiated | EventMode | ContinuousTimeMode | Terminated | ErrorState)
    ME_ONLY(fmi2GetNominalsOfContinuousStates)
    if (nx != NX)
        return (fmi2Status)logError(COMP, "fmi2GetNominalsOfContinuousStates: nx = %zu, but the model has %d states.", nx, NX);
    if (nx > 0 && !x_nominal) return (fmi2Status)logError(COMP, "fmi2GetNominalsOfContinuousStates: x_nominal is NULL.");
    for (size_t i = 0; i < nx; ++i) x_nominal[i] = 1.0;
    return fmi2OK;
}

/* ---- Co-Simulation ------------------------------------------------------------------- */

#define CS_ONLY(name)                                                                            \
    if (COMP->type != CoSimulation)                                                              \
        return (fmi2Status)logError(COMP, #name " is a Co-Simulation function; the instance is Model Exchange.");

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    BEGIN(fmi2SetRealInputDerivatives, Instantiated | InitializationMode | StepMode)
    (void)vr; (void)order; (void)value;
    if (nvr == 0) return fmi2OK;
    return (fmi2Status)logError(COMP, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs = false).");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    BEGIN(fmi2GetRealOutputDerivatives, StepMode | Terminated | ErrorState)
    (void)vr; (void)order; (void)value;
    if (nvr == 0) return fmi2OK;
    return (fmi2Status)logError(COMP, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0).");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    BEGIN(fmi2DoStep, StepMode)
    CS_ONLY(fmi2DoStep)
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    return (fmi2Status)commonDoStep(COMP, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN(fmi2CancelStep, StepMode)
    return (fmi2Status)logError(COMP, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending, nothing to cancel.");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN(fmi2GetStatus, StepMode)
    (void)s; (void)value;
    return (fmi2Status)logError(COMP, "fmi2GetStatus: not supported (no asynchronous steps).");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN(fmi2GetRealStatus, StepMode)
    if (!value) return (fmi2Status)logError(COMP, "fmi2GetRealStatus: value is NULL.");
    if (s == fmi2LastSuccessfulTime) {
        *value = COMP->s.time;
        return fmi2OK;
    }
    return (fmi2Status)logError(COMP, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is supported.");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN(fmi2GetIntegerStatus, StepMode)
    (void)s; (void)value;
    return (fmi2Status)logError(COMP, "fmi2GetIntegerStatus: not supported.");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN(fmi2GetBooleanStatus, StepMode)
    if (!value) return (fmi2Status)logError(COMP, "fmi2GetBooleanStatus: value is NULL.");
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return (fmi2Status)logError(COMP, "fmi2GetBooleanStatus: only fmi2Terminated is supported.");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN(fmi2GetStringStatus, StepMode)
    (void)s; (void)value;
    return (fmi2Status)logError(COMP, "fmi2GetStringStatus: not supported.");
}
