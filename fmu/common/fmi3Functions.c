/* FMI 3.0 API (Model Exchange and Co-Simulation in one binary) over common/model.c. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

#define COMP ((ModelInstance *)instance)

#define BEGIN(name, mask)                                   \
    if (!instance) return fmi3Error;                        \
    if (!allowedIn(COMP, #name, (unsigned)(mask))) return fmi3Error;

#define ANY_STATE (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode | Terminated | ErrorState)
#define GET_STATES ANY_STATE
#define SET_STATES (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode)

static void logMessage3(void *inst, Status status, const char *category, const char *message) {
    ModelInstance *comp = inst;
    fmi3LogMessageCallback cb = (fmi3LogMessageCallback)comp->logger;
    if (cb) cb(comp->componentEnvironment, (fmi3Status)status, category, message);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    BEGIN(fmi3SetDebugLogging, ANY_STATE)
    return (fmi3Status)setDebugLogging(COMP, loggingOn, nCategories, categories);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)visible;
    return createModelInstance(instanceName, instantiationToken, resourcePath, ModelExchange, FMIVersion3,
                               (void *)logMessage, logMessage3, instanceEnvironment, loggingOn);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    ModelInstance *comp = createModelInstance(instanceName, instantiationToken, resourcePath, CoSimulation,
                                              FMIVersion3, (void *)logMessage, logMessage3, instanceEnvironment,
                                              loggingOn);
    if (!comp) return NULL;
    if (eventModeUsed) {
        logError(comp, "fmi3InstantiateCoSimulation: eventModeUsed = true is not supported (hasEventMode = false).");
        freeModelInstance(comp);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        logError(comp, "fmi3InstantiateCoSimulation: intermediate variable access is not supported.");
        freeModelInstance(comp);
        return NULL;
    }
    return comp;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: Scheduled Execution is not supported by this FMU.");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    freeModelInstance(COMP);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    BEGIN(fmi3EnterInitializationMode, Instantiated)
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime))
        return (fmi3Status)logError(COMP, "fmi3EnterInitializationMode: startTime = %g is not finite.", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return (fmi3Status)logError(COMP, "fmi3EnterInitializationMode: stopTime = %g must be >= startTime = %g.",
                                    stopTime, startTime);
    COMP->s.time = startTime;
    COMP->startTime = startTime;
    COMP->stopTimeDefined = stopTimeDefined;
    COMP->stopTime = stopTime;
    return (fmi3Status)enterInitialization(COMP);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    BEGIN(fmi3ExitInitializationMode, InitializationMode)
    return (fmi3Status)exitInitialization(COMP);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    BEGIN(fmi3EnterEventMode, EventMode | ContinuousTimeMode)
    if (COMP->type != ModelExchange)
        return (fmi3Status)logError(COMP, "fmi3EnterEventMode: this Co-Simulation instance has no event mode.");
    COMP->s.state = EventMode;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN(fmi3Terminate, EventMode | ContinuousTimeMode | StepMode)
    COMP->s.state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN(fmi3Reset, ANY_STATE)
    memset(&COMP->s, 0, sizeof(COMP->s));
    COMP->s.state = Instantiated;
    COMP->s.isDirtyValues = true;
    COMP->stopTimeDefined = false;
    setStartValues(COMP);
    return fmi3OK;
}

/* ---- getters and setters ---------------------------------------------------------- */

#define CHECK_ARRAYS(name)                                                                                      \
    if (nValueReferences > 0 && (!valueReferences || !values))                                                  \
        return (fmi3Status)logError(COMP, #name ": valueReferences or values is NULL.");                        \
    if (nValues != nValueReferences)                                                                            \
        return (fmi3Status)logError(COMP, #name ": nValues = %zu but nValueReferences = %zu (all variables are " \
                                    "scalars).", nValues, nValueReferences);

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    BEGIN(fmi3GetFloat64, GET_STATES)
    CHECK_ARRAYS(fmi3GetFloat64)
    for (size_t i = 0; i < nValueReferences; ++i) {
        Status st = getReal(COMP, valueReferences[i], &values[i]);
        if (st > Warning) return (fmi3Status)st;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    BEGIN(fmi3SetFloat64, SET_STATES)
    CHECK_ARRAYS(fmi3SetFloat64)
    for (size_t i = 0; i < nValueReferences; ++i) {
        Status st = setReal(COMP, valueReferences[i], values[i]);
        if (st > Warning) return (fmi3Status)st;
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues) {
    BEGIN(fmi3GetInt32, GET_STATES)
    CHECK_ARRAYS(fmi3GetInt32)
    for (size_t i = 0; i < nValueReferences; ++i) {
        Status st = getInt(COMP, "GetInteger", valueReferences[i], TYPE_BIT(TYPE_INT), &values[i]);
        if (st > Warning) return (fmi3Status)st;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues) {
    BEGIN(fmi3SetInt32, SET_STATES)
    CHECK_ARRAYS(fmi3SetInt32)
    for (size_t i = 0; i < nValueReferences; ++i) {
        Status st = setInt(COMP, "SetInteger", valueReferences[i], TYPE_BIT(TYPE_INT), values[i]);
        if (st > Warning) return (fmi3Status)st;
    }
    return fmi3OK;
}

/* Enumerations are accessed as Int64 in FMI 3 (stored as int32: values beyond it are refused) */
fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int64 values[], size_t nValues) {
    BEGIN(fmi3GetInt64, GET_STATES)
    CHECK_ARRAYS(fmi3GetInt64)
    for (size_t i = 0; i < nValueReferences; ++i) {
        int32_t v = 0;
        Status st = getInt(COMP, "GetInt64", valueReferences[i], TYPE_BIT(TYPE_ENUM), &v);
        if (st > Warning) return (fmi3Status)st;
        values[i] = v;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int64 values[], size_t nValues) {
    BEGIN(fmi3SetInt64, SET_STATES)
    CHECK_ARRAYS(fmi3SetInt64)
    for (size_t i = 0; i < nValueReferences; ++i) {
        if (values[i] < INT32_MIN || values[i] > INT32_MAX)
            return (fmi3Status)logError(COMP, "fmi3SetInt64: value %lld for value reference %u is out of range.",
                                        (long long)values[i], (unsigned)valueReferences[i]);
        Status st = setInt(COMP, "SetInt64", valueReferences[i], TYPE_BIT(TYPE_ENUM), (int32_t)values[i]);
        if (st > Warning) return (fmi3Status)st;
    }
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Boolean values[], size_t nValues) {
    BEGIN(fmi3GetBoolean, GET_STATES)
    CHECK_ARRAYS(fmi3GetBoolean)
    for (size_t i = 0; i < nValueReferences; ++i) {
        int32_t v = 0;
        Status st = getInt(COMP, "GetBoolean", valueReferences[i], TYPE_BIT(TYPE_BOOL), &v);
        if (st > Warning) return (fmi3Status)st;
        values[i] = v != 0;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Boolean values[], size_t nValues) {
    BEGIN(fmi3SetBoolean, SET_STATES)
    CHECK_ARRAYS(fmi3SetBoolean)
    for (size_t i = 0; i < nValueReferences; ++i) {
        Status st = setInt(COMP, "SetBoolean", valueReferences[i], TYPE_BIT(TYPE_BOOL), values[i] ? 1 : 0);
        if (st > Warning) return (fmi3Status)st;
    }
    return fmi3OK;
}

/* types the models do not use: any value reference is invalid for them */
#define NO_VARIABLES_OF_TYPE(fname, T, CONST, mask)                                                              \
    fmi3Status fname(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,  \
                     CONST T values[], size_t nValues) {                                                          \
        BEGIN(fname, mask)                                                                                        \
        (void)values;                                                                                             \
        (void)nValues;                                                                                            \
        if (nValueReferences == 0) return fmi3OK;                                                                 \
        if (!valueReferences) return (fmi3Status)logError(COMP, #fname ": valueReferences is NULL.");             \
        return (fmi3Status)logError(COMP, #fname ": invalid value reference %u (the model has no " #T              \
                                    " variables).", (unsigned)valueReferences[0]);                               \
    }

#define NOTHING
NO_VARIABLES_OF_TYPE(fmi3GetFloat32, fmi3Float32, NOTHING, GET_STATES)
NO_VARIABLES_OF_TYPE(fmi3GetInt8, fmi3Int8, NOTHING, GET_STATES)
NO_VARIABLES_OF_TYPE(fmi3GetUInt8, fmi3UInt8, NOTHING, GET_STATES)
NO_VARIABLES_OF_TYPE(fmi3GetInt16, fmi3Int16, NOTHING, GET_STATES)
NO_VARIABLES_OF_TYPE(fmi3GetUInt16, fmi3UInt16, NOTHING, GET_STATES)
NO_VARIABLES_OF_TYPE(fmi3GetUInt32, fmi3UInt32, NOTHING, GET_STATES)
NO_VARIABLES_OF_TYPE(fmi3GetUInt64, fmi3UInt64, NOTHING, GET_STATES)
NO_VARIABLES_OF_TYPE(fmi3GetString, fmi3String, NOTHING, GET_STATES)
NO_VARIABLES_OF_TYPE(fmi3SetFloat32, fmi3Float32, const, SET_STATES)
NO_VARIABLES_OF_TYPE(fmi3SetInt8, fmi3Int8, const, SET_STATES)
NO_VARIABLES_OF_TYPE(fmi3SetUInt8, fmi3UInt8, const, SET_STATES)
NO_VARIABLES_OF_TYPE(fmi3SetInt16, fmi3Int16, const, SET_STATES)
NO_VARIABLES_OF_TYPE(fmi3SetUInt16, fmi3UInt16, const, SET_STATES)
NO_VARIABLES_OF_TYPE(fmi3SetUInt32, fmi3UInt32, const, SET_STATES)
NO_VARIABLES_OF_TYPE(fmi3SetUInt64, fmi3UInt64, const, SET_STATES)
NO_VARIABLES_OF_TYPE(fmi3SetString, fmi3String, const, SET_STATES)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    BEGIN(fmi3GetBinary, GET_STATES)
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    if (nValueReferences == 0) return fmi3OK;
    return (fmi3Status)logError(COMP, "fmi3GetBinary: invalid value reference (the model has no Binary variables).");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    BEGIN(fmi3SetBinary, SET_STATES)
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    if (nValueReferences == 0) return fmi3OK;
    return (fmi3Status)logError(COMP, "fmi3SetBinary: invalid value reference (the model has no Binary variables).");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    BEGIN(fmi3GetClock, GET_STATES)
    (void)valueReferences; (void)values;
    if (nValueReferences == 0) return fmi3OK;
    return (fmi3Status)logError(COMP, "fmi3GetClock: the model has no clocks.");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    BEGIN(fmi3SetClock, SET_STATES)
    (void)valueReferences; (void)values;
    if (nValueReferences == 0) return fmi3OK;
    return (fmi3Status)logError(COMP, "fmi3SetClock: the model has no clocks.");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    BEGIN(fmi3GetNumberOfVariableDependencies, ANY_STATE)
    (void)valueReference; (void)nDependencies;
    return (fmi3Status)logError(COMP, "fmi3GetNumberOfVariableDependencies: not supported (see modelDescription.xml).");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    BEGIN(fmi3GetVariableDependencies, ANY_STATE)
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    return (fmi3Status)logError(COMP, "fmi3GetVariableDependencies: not supported (see modelDescription.xml).");
}

/* ---- FMU state -------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN(fmi3GetFMUState, ANY_STATE)
    if (!FMUState) return (fmi3Status)logError(COMP, "fmi3GetFMUState: FMUState is NULL.");
    Snapshot *snap = getSnapshot(COMP);
    if (!snap) return fmi3Error;
    *FMUState = snap;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    BEGIN(fmi3SetFMUState, ANY_STATE)
    return (fmi3Status)setSnapshot(COMP, FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN(fmi3FreeFMUState, ANY_STATE)
    if (!FMUState) return (fmi3Status)logError(COMP, "fmi3FreeFMUState: FMUState is NULL.");
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    BEGIN(fmi3SerializedFMUStateSize, ANY_STATE)
    if (!FMUState || !size) return (fmi3Status)logError(COMP, "fmi3SerializedFMUStateSize: NULL argument.");
    *size = sizeof(Snapshot);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size) {
    BEGIN(fmi3SerializeFMUState, ANY_STATE)
    if (!FMUState || !serializedState) return (fmi3Status)logError(COMP, "fmi3SerializeFMUState: NULL argument.");
    if (size < sizeof(Snapshot))
        return (fmi3Status)logError(COMP, "fmi3SerializeFMUState: size = %zu is smaller than the state (%zu bytes).",
                                    size, sizeof(Snapshot));
    memcpy(serializedState, FMUState, sizeof(Snapshot));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    BEGIN(fmi3DeserializeFMUState, ANY_STATE)
    Snapshot *snap = NULL;
    Status st = deserializeSnapshot(COMP, (const char *)serializedState, size, &snap);
    if (st != OK) return (fmi3Status)st;
    if (!FMUState) {
        free(snap);
        return (fmi3Status)logError(COMP, "fmi3DeserializeFMUState: FMUState is NULL.");
    }
    *FMUState = snap;
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    BEGIN(fmi3GetDirectionalDerivative, InitializationMode | EventMode | ContinuousTimeMode | StepMode)
    if (nSeed != nKnowns || nSensitivity != nUnknowns)
        return (fmi3Status)logError(COMP, "fmi3GetDirectionalDerivative: nSeed (%zu) must equal nKnowns (%zu) and "
                                    "nSensitivity (%zu) nUnknowns (%zu).", nSeed, nKnowns, nSensitivity, nUnknowns);
    return (fmi3Status)commonDirectionalDerivative(COMP, unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    BEGIN(fmi3GetAdjointDerivative, InitializationMode | EventMode | ContinuousTimeMode | StepMode)
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return (fmi3Status)logError(COMP, "fmi3GetAdjointDerivative: not supported (providesAdjointDerivatives = false).");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    BEGIN(fmi3EnterConfigurationMode, Instantiated | StepMode | EventMode)
    return (fmi3Status)logError(COMP, "fmi3EnterConfigurationMode: the model has no structural parameters.");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    BEGIN(fmi3ExitConfigurationMode, ANY_STATE)
    return (fmi3Status)logError(COMP, "fmi3ExitConfigurationMode: not in configuration mode.");
}

#define NO_CLOCKS(name, ...)                                                                     \
    fmi3Status name(fmi3Instance instance, __VA_ARGS__) {                                        \
        BEGIN(name, ANY_STATE)                                                                   \
        return (fmi3Status)logError(COMP, #name ": the model has no clocks.");                    \
    }

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
NO_CLOCKS(fmi3GetIntervalDecimal, const fmi3ValueReference valueReferences[], size_t nValueReferences,
          fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
NO_CLOCKS(fmi3GetIntervalFraction, const fmi3ValueReference valueReferences[], size_t nValueReferences,
          fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
NO_CLOCKS(fmi3GetShiftDecimal, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[])
NO_CLOCKS(fmi3GetShiftFraction, const fmi3ValueReference valueReferences[], size_t nValueReferences,
          fmi3UInt64 counters[], fmi3UInt64 resolutions[])
NO_CLOCKS(fmi3SetIntervalDecimal, const fmi3ValueReference valueReferences[], size_t nValueReferences,
          const fmi3Float64 intervals[])
NO_CLOCKS(fmi3SetIntervalFraction, const fmi3ValueReference valueReferences[], size_t nValueReferences,
          const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
NO_CLOCKS(fmi3SetShiftDecimal, const fmi3ValueReference valueReferences[], size_t nValueReferences,
          const fmi3Float64 shifts[])
NO_CLOCKS(fmi3SetShiftFraction, const fmi3ValueReference valueReferences[], size_t nValueReferences,
          const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
NO_CLOCKS(fmi3ActivateModelPartition, fmi3ValueReference clockReference, fmi3Float64 activationTime)
#pragma GCC diagnostic pop

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    BEGIN(fmi3EvaluateDiscreteStates, EventMode | InitializationMode)
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    BEGIN(fmi3UpdateDiscreteStates, EventMode)
    Status st = commonUpdateDiscreteStates(COMP);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = COMP->s.newDiscreteStatesNeeded;
    if (terminateSimulation) *terminateSimulation = COMP->s.terminateSimulation;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = COMP->s.valuesOfContinuousStatesChanged;
    if (nextEventTimeDefined) *nextEventTimeDefined = COMP->s.nextEventTimeDefined;
    if (nextEventTime) *nextEventTime = COMP->s.nextEventTime;
    return (fmi3Status)st;
}

/* ---- Model Exchange ------------------------------------------------------------------ */

#define ME_ONLY(name)                                                                            \
    if (COMP->type != ModelExchange)                                                             \
        return (fmi3Status)logError(COMP, #name " is a Model Exchange function; the instance is Co-Simulation.");

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    BEGIN(fmi3EnterContinuousTimeMode, EventMode)
    ME_ONLY(fmi3EnterContinuousTimeMode)
    COMP->s.state = ContinuousTimeMode;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    BEGIN(fmi3CompletedIntegratorStep, ContinuousTimeMode)
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation)
        return (fmi3Status)logError(COMP, "fmi3CompletedIntegratorStep: NULL output argument.");
    *enterEventMode = fmi3False;
    *terminateSimulation = fmi3False;
    return (fmi3Status)completedIntegratorStep(COMP);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    BEGIN(fmi3SetTime, EventMode | ContinuousTimeMode)
    ME_ONLY(fmi3SetTime)
    return (fmi3Status)commonSetTime(COMP, time);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates) {
    BEGIN(fmi3SetContinuousStates, ContinuousTimeMode)
    ME_ONLY(fmi3SetContinuousStates)
    return (fmi3Status)commonSetContinuousStates(COMP, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates) {
    BEGIN(fmi3GetContinuousStateDerivatives, InitializationMode | EventMode | ContinuousTimeMode | Terminated | ErrorState)
    ME_ONLY(fmi3GetContinuousStateDerivatives)
    return (fmi3Status)commonGetDerivatives(COMP, derivatives, nContinuousStates);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    BEGIN(fmi3GetEventIndicators, InitializationMode | EventMode | ContinuousTimeMode | Terminated | ErrorState)
    ME_ONLY(fmi3GetEventIndicators)
    return (fmi3Status)commonGetEventIndicators(COMP, eventIndicators, nEventIndicators);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    BEGIN(fmi3GetContinuousStates, InitializationMode | EventMode | ContinuousTimeMode | Terminated | ErrorState)
    ME_ONLY(fmi3GetContinuousStates)
    return (fmi3Status)commonGetContinuousStates(COMP, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    BEGIN(fmi3GetNominalsOfContinuousStates, ANY_STATE)
    ME_ONLY(fmi3GetNominalsOfContinuousStates)
    if (nContinuousStates != NX)
        return (fmi3Status)logError(COMP, "fmi3GetNominalsOfContinuousStates: nContinuousStates = %zu, but the model "
                                    "has %d states.", nContinuousStates, NX);
    if (nContinuousStates > 0 && !nominals) return (fmi3Status)logError(COMP, "fmi3GetNominalsOfContinuousStates: NULL.");
    for (size_t i = 0; i < nContinuousStates; ++i) nominals[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    BEGIN(fmi3GetNumberOfEventIndicators, ANY_STATE)
    if (!nEventIndicators) return (fmi3Status)logError(COMP, "fmi3GetNumberOfEventIndicators: NULL argument.");
    *nEventIndicators = NZ;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    BEGIN(fmi3GetNumberOfContinuousStates, ANY_STATE)
    if (!nContinuousStates) return (fmi3Status)logError(COMP, "fmi3GetNumberOfContinuousStates: NULL argument.");
    *nContinuousStates = NX;
    return fmi3OK;
}

/* ---- Co-Simulation ------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    BEGIN(fmi3EnterStepMode, EventMode)
    return (fmi3Status)logError(COMP, "fmi3EnterStepMode: the instance has no event mode (hasEventMode = false).");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    BEGIN(fmi3GetOutputDerivatives, StepMode | Terminated | ErrorState)
    (void)valueReferences; (void)orders; (void)values; (void)nValues;
    if (nValueReferences == 0) return fmi3OK;
    return (fmi3Status)logError(COMP, "fmi3GetOutputDerivatives: not supported (maxOutputDerivativeOrder = 0).");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    BEGIN(fmi3DoStep, StepMode)
    (void)noSetFMUStatePriorToCurrentPoint;
    if (COMP->type != CoSimulation)
        return (fmi3Status)logError(COMP, "fmi3DoStep is a Co-Simulation function; the instance is Model Exchange.");
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return (fmi3Status)logError(COMP, "fmi3DoStep: NULL output argument.");
    Status st = commonDoStep(COMP, currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = COMP->s.time;
    return (fmi3Status)st;
}
