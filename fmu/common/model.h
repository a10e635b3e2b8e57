/* Generic part of an FMU model: the instance, its calling-sequence state and the
 * interface a model implements.  Shared by fmi2Functions.c and fmi3Functions.c.
 *
 * Layout after the Modelica Reference FMUs: each model folder has config.h (identifier,
 * sizes, ModelData) and model.c (its variables' equations); everything here is generic.
 * The variable table (names, causality, ranges) is generated from the model's
 * model.json into variables.h, so the C code and modelDescription.xml agree.
 */
#ifndef FMU_COMMON_MODEL_H
#define FMU_COMMON_MODEL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define FMU_INTERNAL __attribute__((visibility("hidden")))

typedef enum { OK = 0, Warning, Discard, Error, Fatal } Status;

typedef enum { ModelExchange = 0, CoSimulation = 1 } InterfaceType;

typedef enum { FMIVersion2 = 2, FMIVersion3 = 3 } FMIVersion;

/* Calling-sequence states (bit mask, so a function lists the states it is legal in). */
typedef enum {
    StartAndEnd        = 1 << 0,
    Instantiated       = 1 << 1,
    InitializationMode = 1 << 2,
    EventMode          = 1 << 3,
    ContinuousTimeMode = 1 << 4,
    StepMode           = 1 << 5,
    Terminated         = 1 << 6,
    ErrorState         = 1 << 7
} ModelState;

/* Integer, Boolean and Enumeration variables are all stored as int32 (ModelData.iv) */
typedef enum { TYPE_REAL = 0, TYPE_INT = 1, TYPE_BOOL = 2, TYPE_ENUM = 3 } VarType;
#define TYPE_BIT(t) (1u << (t))

typedef enum {
    CAUS_INDEPENDENT = 0, CAUS_PARAMETER, CAUS_INPUT, CAUS_OUTPUT, CAUS_LOCAL
} Causality;

/* One variable of the model (index = value reference). */
typedef struct {
    const char *name;
    VarType type;
    Causality causality;
    double lo, hi;        /* admissible range */
    bool lo_open, hi_open;/* strict bounds: (lo, ...) instead of [lo, ...] */
    double start;
} VarInfo;

/* log categories */
#define LOG_EVENTS  (1u << 0)
#define LOG_WARNING (1u << 1)
#define LOG_ERROR   (1u << 2)
#define LOG_CALLS   (1u << 3)
#define LOG_ALL     (LOG_EVENTS | LOG_WARNING | LOG_ERROR | LOG_CALLS)

typedef void (*LogMessageFn)(void *instance, Status status, const char *category, const char *message);

#include "config.h"   /* the model's MODEL_IDENTIFIER, NX, NZ, NV, ModelData, VARS */

typedef struct {
    /* everything that defines the model's state: copied by get/set FMU state */
    double time;
    ModelState state;
    bool isDirtyValues;
    bool newDiscreteStatesNeeded;
    bool terminateSimulation;
    bool valuesOfContinuousStatesChanged;
    bool nextEventTimeDefined;
    double nextEventTime;
    double inputTime;       /* the time the inputs hold values of: when last set, or the start of a step */
    ModelData M;
} InstanceState;

typedef struct ModelInstance {
    InstanceState s;
    char *instanceName;
    char *resourceLocation;
    InterfaceType type;
    FMIVersion fmiVersion;
    unsigned logMask;       /* categories enabled by SetDebugLogging */
    bool loggingOn;
    void *componentEnvironment;
    void *logger;           /* fmi2CallbackLogger or fmi3LogMessageCallback */
    LogMessageFn logMessage;/* adapter for the version's logger */
    double startTime, stopTime;
    bool stopTimeDefined;
} ModelInstance;

/* ---- generic helpers (common/model.c) --------------------------------------------- */
FMU_INTERNAL ModelInstance *createModelInstance(const char *instanceName, const char *token,
                                                const char *resourceLocation, InterfaceType type,
                                                FMIVersion version, void *logger, LogMessageFn logMessage,
                                                void *env, bool loggingOn);
FMU_INTERNAL void freeModelInstance(ModelInstance *comp);
FMU_INTERNAL void logEvent(ModelInstance *comp, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
FMU_INTERNAL Status logError(ModelInstance *comp, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
FMU_INTERNAL void logWarning(ModelInstance *comp, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
FMU_INTERNAL void logCall(ModelInstance *comp, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
FMU_INTERNAL const char *stateName(ModelState s);
/* the name of a generic call ("GetReal") in the instance's FMI version ("fmi3GetFloat64") */
FMU_INTERNAL const char *fmiCallName(const ModelInstance *comp, const char *call);
FMU_INTERNAL bool allowedIn(ModelInstance *comp, const char *function, unsigned mask);
FMU_INTERNAL Status setDebugLogging(ModelInstance *comp, bool loggingOn, size_t n, const char *const categories[]);

FMU_INTERNAL Status getReal(ModelInstance *comp, uint32_t vr, double *value);
FMU_INTERNAL Status setReal(ModelInstance *comp, uint32_t vr, double value);
/* a non-Real variable whose type is in `types` (TYPE_BIT mask); `call` names the FMI call in messages */
FMU_INTERNAL Status getInt(ModelInstance *comp, const char *call, uint32_t vr, unsigned types, int32_t *value);
FMU_INTERNAL Status setInt(ModelInstance *comp, const char *call, uint32_t vr, unsigned types, int32_t value);
FMU_INTERNAL Status checkRange(ModelInstance *comp, uint32_t vr, double value);
FMU_INTERNAL Status checkVrType(ModelInstance *comp, const char *function, uint32_t vr, VarType type);
/* Error (naming the variable) if a Real variable is not finite */
FMU_INTERNAL Status checkFinite(ModelInstance *comp, const char *where);

FMU_INTERNAL Status enterInitialization(ModelInstance *comp);
FMU_INTERNAL Status exitInitialization(ModelInstance *comp);
FMU_INTERNAL Status commonDoStep(ModelInstance *comp, double currentCommunicationPoint, double h);
FMU_INTERNAL Status commonUpdateDiscreteStates(ModelInstance *comp);
FMU_INTERNAL Status commonSetContinuousStates(ModelInstance *comp, const double x[], size_t nx);
FMU_INTERNAL Status commonGetContinuousStates(ModelInstance *comp, double x[], size_t nx);
FMU_INTERNAL Status commonGetDerivatives(ModelInstance *comp, double dx[], size_t nx);
FMU_INTERNAL Status commonGetEventIndicators(ModelInstance *comp, double z[], size_t nz);
FMU_INTERNAL Status commonSetTime(ModelInstance *comp, double time);
FMU_INTERNAL Status commonDirectionalDerivative(ModelInstance *comp, const uint32_t unknowns[], size_t nU,
                                                const uint32_t knowns[], size_t nK,
                                                const double seed[], double sensitivity[]);

/* FMU state snapshots: a flat copy of InstanceState with a header */
typedef struct {
    uint32_t magic;
    uint32_t size;
    InstanceState s;
} Snapshot;
#define SNAPSHOT_MAGIC 0x46535431u
FMU_INTERNAL Snapshot *getSnapshot(ModelInstance *comp);
FMU_INTERNAL Status setSnapshot(ModelInstance *comp, const Snapshot *snap);
FMU_INTERNAL Status deserializeSnapshot(ModelInstance *comp, const char *bytes, size_t size, Snapshot **out);

/* ---- what each model implements (model.c) ------------------------------------------ */
FMU_INTERNAL void setStartValues(ModelInstance *comp);
/* cross-variable checks and initial discrete state at the end of initialization */
FMU_INTERNAL Status initializeModel(ModelInstance *comp);
/* outputs from state and inputs (called lazily when values are dirty) */
FMU_INTERNAL Status calculateValues(ModelInstance *comp);
FMU_INTERNAL void getContinuousStates(ModelInstance *comp, double x[]);
FMU_INTERNAL void setContinuousStates(ModelInstance *comp, const double x[]);
FMU_INTERNAL Status getDerivatives(ModelInstance *comp, double dx[]);
FMU_INTERNAL Status getEventIndicators(ModelInstance *comp, double z[]);
FMU_INTERNAL Status eventUpdate(ModelInstance *comp);
FMU_INTERNAL Status completedIntegratorStep(ModelInstance *comp);
/* exact co-simulation step from s.time to s.time + h (updates s.time) */
FMU_INTERNAL Status doStep(ModelInstance *comp, double h);
/* directional derivative w.r.t. inputs and continuous states */
FMU_INTERNAL Status directionalDerivative(ModelInstance *comp, const uint32_t unknowns[], size_t nU,
                                          const uint32_t knowns[], size_t nK,
                                          const double seed[], double sensitivity[]);

#define R(name) (comp->s.M.r[VR_##name])
#define I(name) (comp->s.M.iv[VR_##name - NR])

#endif
