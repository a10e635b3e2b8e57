/* Generic FMU logic shared by both models and both FMI versions: instance lifetime,
 * logging, calling-sequence checks, checked variable access and FMU state snapshots. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

static char *copyString(const char *s) {
    if (!s) return NULL;
    size_t n = strlen(s) + 1;
    char *c = malloc(n);
    if (c) memcpy(c, s, n);
    return c;
}

ModelInstance *createModelInstance(const char *instanceName, const char *token, const char *resourceLocation,
                                   InterfaceType type, FMIVersion version, void *logger,
                                   LogMessageFn logMessage, void *env, bool loggingOn) {
    if (!instanceName || instanceName[0] == '\0') {
        if (logger && logMessage) {
            ModelInstance tmp;
            memset(&tmp, 0, sizeof(tmp));
            tmp.instanceName = "?";
            tmp.logger = logger;
            tmp.logMessage = logMessage;
            tmp.componentEnvironment = env;
            logMessage(&tmp, Error, "logStatusError", "Missing instanceName: a non-empty string is required.");
        }
        return NULL;
    }
    ModelInstance *comp = calloc(1, sizeof(ModelInstance));
    if (!comp) return NULL;
    comp->instanceName = copyString(instanceName);
    comp->resourceLocation = copyString(resourceLocation);
    comp->type = type;
    comp->fmiVersion = version;
    comp->logger = logger;
    comp->logMessage = logMessage;
    comp->componentEnvironment = env;
    comp->loggingOn = loggingOn;
    comp->logMask = loggingOn ? LOG_ALL : 0;
    if (!comp->instanceName) {
        freeModelInstance(comp);
        return NULL;
    }
    if (!token || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        logError(comp, "Wrong instantiation token (GUID) \"%s\": this binary expects \"%s\".",
                 token ? token : "(null)", INSTANTIATION_TOKEN);
        freeModelInstance(comp);
        return NULL;
    }
    comp->s.time = 0.0;
    comp->s.state = Instantiated;
    comp->s.isDirtyValues = true;
    setStartValues(comp);
    return comp;
}

void freeModelInstance(ModelInstance *comp) {
    if (!comp) return;
    free(comp->instanceName);
    free(comp->resourceLocation);
    free(comp);
}

/* Messages begin with the generic name of the call that failed ("GetReal: ..."); the log names the
 * function of the instance's FMI version (fmi2GetReal, fmi3GetFloat64). */
static const char *const CALL_NAMES[][3] = {
    {"GetReal", "fmi2GetReal", "fmi3GetFloat64"},
    {"SetReal", "fmi2SetReal", "fmi3SetFloat64"},
    {"GetInteger", "fmi2GetInteger", "fmi3GetInt32"},
    {"SetInteger", "fmi2SetInteger", "fmi3SetInt32"},
    {"GetBoolean", "fmi2GetBoolean", "fmi3GetBoolean"},
    {"SetBoolean", "fmi2SetBoolean", "fmi3SetBoolean"},
    {"GetInt64", "fmi2GetInteger", "fmi3GetInt64"},
    {"SetInt64", "fmi2SetInteger", "fmi3SetInt64"},
    {"DoStep", "fmi2DoStep", "fmi3DoStep"},
    {"ExitInitializationMode", "fmi2ExitInitializationMode", "fmi3ExitInitializationMode"},
    {"GetDirectionalDerivative", "fmi2GetDirectionalDerivative", "fmi3GetDirectionalDerivative"},
    {"GetDerivatives", "fmi2GetDerivatives", "fmi3GetContinuousStateDerivatives"},
    {"GetEventIndicators", "fmi2GetEventIndicators", "fmi3GetEventIndicators"},
    {"GetContinuousStates", "fmi2GetContinuousStates", "fmi3GetContinuousStates"},
    {"SetContinuousStates", "fmi2SetContinuousStates", "fmi3SetContinuousStates"},
    {"SetTime", "fmi2SetTime", "fmi3SetTime"},
    {"SetDebugLogging", "fmi2SetDebugLogging", "fmi3SetDebugLogging"},
    {"GetFMUState", "fmi2GetFMUstate", "fmi3GetFMUState"},
    {"SetFMUState", "fmi2SetFMUstate", "fmi3SetFMUState"},
    {"DeSerializeFMUState", "fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
};

const char *fmiCallName(const ModelInstance *comp, const char *call) {
    for (size_t i = 0; i < sizeof(CALL_NAMES) / sizeof(CALL_NAMES[0]); ++i)
        if (strcmp(call, CALL_NAMES[i][0]) == 0) return CALL_NAMES[i][comp->fmiVersion == FMIVersion3 ? 2 : 1];
    return call;
}

static void vlog(ModelInstance *comp, Status status, const char *category, const char *fmt, va_list ap) {
    if (!comp || !comp->logger || !comp->logMessage) return;
    char raw[1024], buf[1100];
    vsnprintf(raw, sizeof(raw), fmt, ap);
    size_t n = strcspn(raw, ": (");
    char call[64];
    if (n > 0 && n < sizeof(call) && raw[n] != '\0') {
        memcpy(call, raw, n);
        call[n] = '\0';
        snprintf(buf, sizeof(buf), "%s%s", fmiCallName(comp, call), raw + n);
    } else {
        snprintf(buf, sizeof(buf), "%s", raw);
    }
    /* the message goes to a printf-style logger in FMI 2: keep it free of '%' */
    for (char *p = buf; *p; ++p)
        if (*p == '%') *p = '#';
    comp->logMessage(comp, status, category, buf);
}

void logEvent(ModelInstance *comp, const char *fmt, ...) {
    if (!comp || !(comp->logMask & LOG_EVENTS)) return;
    va_list ap;
    va_start(ap, fmt);
    vlog(comp, OK, "logEvents", fmt, ap);
    va_end(ap);
}

void logCall(ModelInstance *comp, const char *fmt, ...) {
    if (!comp || !(comp->logMask & LOG_CALLS)) return;
    va_list ap;
    va_start(ap, fmt);
    vlog(comp, OK, "logCalls", fmt, ap);
    va_end(ap);
}

void logWarning(ModelInstance *comp, const char *fmt, ...) {
    if (!comp || !(comp->logMask & LOG_WARNING)) return;
    va_list ap;
    va_start(ap, fmt);
    vlog(comp, Warning, "logStatusWarning", fmt, ap);
    va_end(ap);
}

/* Errors are always reported: the caller must learn why the call failed. */
Status logError(ModelInstance *comp, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(comp, Error, "logStatusError", fmt, ap);
    va_end(ap);
    return Error;
}

const char *stateName(ModelState s) {
    switch (s) {
    case StartAndEnd: return "StartAndEnd";
    case Instantiated: return "Instantiated";
    case InitializationMode: return "InitializationMode";
    case EventMode: return "EventMode";
    case ContinuousTimeMode: return "ContinuousTimeMode";
    case StepMode: return "StepMode";
    case Terminated: return "Terminated";
    case ErrorState: return "Error";
    }
    return "unknown";
}

bool allowedIn(ModelInstance *comp, const char *function, unsigned mask) {
    if (!comp) return false;
    logCall(comp, "%s", function);
    if (comp->s.state & mask) return true;
    logError(comp, "%s must not be called in state %s (illegal call sequence).", function,
             stateName(comp->s.state));
    return false;
}

static const char *const CATEGORIES[] = {"logEvents", "logStatusWarning", "logStatusError", "logCalls"};
static const unsigned CATEGORY_BITS[] = {LOG_EVENTS, LOG_WARNING, LOG_ERROR, LOG_CALLS};

Status setDebugLogging(ModelInstance *comp, bool loggingOn, size_t n, const char *const categories[]) {
    comp->loggingOn = loggingOn;
    if (!loggingOn) {
        comp->logMask = 0;
        return OK;
    }
    if (n == 0) {
        comp->logMask = LOG_ALL;
        return OK;
    }
    if (!categories) return logError(comp, "SetDebugLogging: categories is NULL but nCategories = %zu.", n);
    unsigned mask = 0;
    for (size_t i = 0; i < n; ++i) {
        bool found = false;
        for (size_t k = 0; k < sizeof(CATEGORIES) / sizeof(CATEGORIES[0]); ++k) {
            if (categories[i] && strcmp(categories[i], CATEGORIES[k]) == 0) {
                mask |= CATEGORY_BITS[k];
                found = true;
            }
        }
        if (!found)
            return logError(comp, "SetDebugLogging: unknown log category \"%s\" (valid: logEvents, "
                                  "logStatusWarning, logStatusError, logCalls).",
                            categories[i] ? categories[i] : "(null)");
    }
    comp->logMask = mask;
    return OK;
}

/* ---- variable access ---------------------------------------------------------------- */

static const char *typeName(VarType t) {
    switch (t) {
    case TYPE_REAL: return "Real/Float64";
    case TYPE_INT: return "Integer/Int32";
    case TYPE_BOOL: return "Boolean";
    case TYPE_ENUM: return "Enumeration (FMI 2: Integer, FMI 3: Int64)";
    }
    return "unknown";
}

static Status checkVrTypes(ModelInstance *comp, const char *function, uint32_t vr, unsigned types) {
    if (vr >= NV)
        return logError(comp, "%s: invalid value reference %u (valid value references are 0 to %d).",
                        function, (unsigned)vr, NV - 1);
    if (!(TYPE_BIT(VARS[vr].type) & types))
        return logError(comp, "%s: value reference %u (%s) is of type %s, which this function does not access.",
                        function, (unsigned)vr, VARS[vr].name, typeName(VARS[vr].type));
    return OK;
}

Status checkVrType(ModelInstance *comp, const char *function, uint32_t vr, VarType type) {
    return checkVrTypes(comp, function, vr, TYPE_BIT(type));
}

Status checkRange(ModelInstance *comp, uint32_t vr, double value) {
    const VarInfo *v = &VARS[vr];
    const char *open_lo = (v->lo_open || isinf(v->lo)) ? "(" : "[";
    const char *open_hi = (v->hi_open || isinf(v->hi)) ? ")" : "]";
    if (!isfinite(value))
        return logError(comp, "%s = %g is not a finite number (valid range %s%g, %g%s).", v->name, value,
                        open_lo, v->lo, v->hi, open_hi);
    bool bad = v->lo_open ? !(value > v->lo) : !(value >= v->lo);
    bad = bad || (v->hi_open ? !(value < v->hi) : !(value <= v->hi));
    if (bad)
        return logError(comp, "%s = %g is out of range: valid range is %s%g, %g%s.", v->name, value, open_lo,
                        v->lo, v->hi, open_hi);
    return OK;
}

static Status checkSettable(ModelInstance *comp, uint32_t vr) {
    const VarInfo *v = &VARS[vr];
    if (v->causality == CAUS_PARAMETER) {
        if (comp->s.state & (Instantiated | InitializationMode)) return OK;
        return logError(comp, "Parameter %s (fixed) can only be set before the end of initialization, "
                              "not in state %s.", v->name, stateName(comp->s.state));
    }
    if (v->causality == CAUS_INPUT) {
        if (comp->s.state & (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode))
            return OK;
        return logError(comp, "Input %s cannot be set in state %s.", v->name, stateName(comp->s.state));
    }
    return logError(comp, "Variable %s (value reference %u) is not an input or parameter and cannot be set.",
                    v->name, (unsigned)vr);
}

/* Never an OK status with a non-finite value: after the model computed its variables (or
 * stepped), every Real variable must be finite; the first one that is not is named. */
Status checkFinite(ModelInstance *comp, const char *where) {
    for (uint32_t vr = 1; vr < NR; ++vr) {
        if (VARS[vr].type == TYPE_REAL && !isfinite(comp->s.M.r[vr]))
            return logError(comp, "%s: %s = %g is not finite (float overflow or invalid operation at t = %g); "
                                  "the parameters or inputs are out of the range this model can represent.",
                            where, VARS[vr].name, comp->s.M.r[vr], comp->s.time);
    }
    return OK;
}

/* calculateValues, then the finiteness check */
static Status calculateChecked(ModelInstance *comp, const char *where) {
    Status st = calculateValues(comp);
    if (st > Warning) return st;
    Status st2 = checkFinite(comp, where);
    return st2 > st ? st2 : st;
}

Status getReal(ModelInstance *comp, uint32_t vr, double *value) {
    if (vr >= NV || VARS[vr].type != TYPE_REAL)
        return checkVrType(comp, "GetReal", vr, TYPE_REAL);
    if (comp->s.isDirtyValues) {
        Status st = calculateChecked(comp, "GetReal");
        if (st > Warning) return st;
        comp->s.isDirtyValues = false;
    }
    *value = (vr == 0) ? comp->s.time : comp->s.M.r[vr];
    return OK;
}

Status setReal(ModelInstance *comp, uint32_t vr, double value) {
    Status st = checkVrType(comp, "SetReal", vr, TYPE_REAL);
    if (st != OK) return st;
    if ((st = checkSettable(comp, vr)) != OK) return st;
    if ((st = checkRange(comp, vr, value)) != OK) return st;
    comp->s.M.r[vr] = value;
    if (VARS[vr].causality == CAUS_INPUT) comp->s.inputTime = comp->s.time;
    comp->s.isDirtyValues = true;
    return OK;
}

Status getInt(ModelInstance *comp, const char *call, uint32_t vr, unsigned types, int32_t *value) {
    Status st = checkVrTypes(comp, call, vr, types);
    if (st != OK) return st;
    if (comp->s.isDirtyValues) {
        st = calculateChecked(comp, call);
        if (st > Warning) return st;
        comp->s.isDirtyValues = false;
    }
    *value = comp->s.M.iv[vr - NR];
    return OK;
}

Status setInt(ModelInstance *comp, const char *call, uint32_t vr, unsigned types, int32_t value) {
    Status st = checkVrTypes(comp, call, vr, types);
    if (st != OK) return st;
    if ((st = checkSettable(comp, vr)) != OK) return st;
    if (VARS[vr].type == TYPE_BOOL) value = value != 0; /* any non-zero fmi2Boolean is true */
    if ((st = checkRange(comp, vr, (double)value)) != OK) return st;
    comp->s.M.iv[vr - NR] = value;
    if (VARS[vr].causality == CAUS_INPUT) comp->s.inputTime = comp->s.time;
    comp->s.isDirtyValues = true;
    return OK;
}

/* ---- life cycle ------------------------------------------------------------------- */

Status enterInitialization(ModelInstance *comp) {
    comp->s.state = InitializationMode;
    comp->s.isDirtyValues = true;
    return OK;
}

Status exitInitialization(ModelInstance *comp) {
    comp->s.inputTime = comp->s.time;
    Status st = initializeModel(comp);
    if (st > Warning) return st;
    comp->s.isDirtyValues = true;
    Status st2 = calculateChecked(comp, "ExitInitializationMode");
    if (st2 > Warning) return st2;
    comp->s.isDirtyValues = false;
    comp->s.state = (comp->type == ModelExchange) ? EventMode : StepMode;
    return st;
}

Status commonDoStep(ModelInstance *comp, double currentCommunicationPoint, double h) {
    if (!isfinite(h) || !(h > 0.0))
        return logError(comp, "DoStep: communicationStepSize = %g must be a finite number > 0.", h);
    if (!isfinite(currentCommunicationPoint))
        return logError(comp, "DoStep: currentCommunicationPoint = %g is not finite.", currentCommunicationPoint);
    double tol = 1e-9 * (1.0 + fabs(comp->s.time));
    if (fabs(currentCommunicationPoint - comp->s.time) > tol)
        return logError(comp, "DoStep: currentCommunicationPoint = %.17g differs from the FMU's time %.17g "
                              "(the FMU cannot jump in time).", currentCommunicationPoint, comp->s.time);
    if (comp->stopTimeDefined && currentCommunicationPoint + h > comp->stopTime + tol)
        return logError(comp, "DoStep: step to %.17g goes past the stop time %.17g.",
                        currentCommunicationPoint + h, comp->stopTime);
    comp->s.time = currentCommunicationPoint;
    comp->s.inputTime = currentCommunicationPoint; /* the inputs held now are the samples at this point */
    if (comp->s.isDirtyValues) {
        Status st = calculateValues(comp);
        if (st > Warning) return st;
    }
    Status st = doStep(comp, h);
    comp->s.isDirtyValues = true;
    if (st > Warning) return st;
    Status st2 = calculateChecked(comp, "DoStep");
    if (st2 > Warning) return st2;
    comp->s.isDirtyValues = false;
    return st;
}

Status commonUpdateDiscreteStates(ModelInstance *comp) {
    comp->s.newDiscreteStatesNeeded = false;
    comp->s.terminateSimulation = false;
    comp->s.valuesOfContinuousStatesChanged = false;
    comp->s.nextEventTimeDefined = false;
    Status st = eventUpdate(comp);
    comp->s.isDirtyValues = true;
    return st;
}

Status commonSetTime(ModelInstance *comp, double time) {
    if (!isfinite(time)) return logError(comp, "SetTime: time = %g is not finite.", time);
    comp->s.time = time;
    comp->s.isDirtyValues = true;
    return OK;
}

Status commonSetContinuousStates(ModelInstance *comp, const double x[], size_t nx) {
    if (nx != NX) return logError(comp, "SetContinuousStates: nx = %zu, but the model has %d states.", nx, NX);
    if (NX > 0 && !x) return logError(comp, "SetContinuousStates: x is NULL.");
    for (size_t i = 0; i < nx; ++i)
        if (!isfinite(x[i]))
            return logError(comp, "SetContinuousStates: x[%zu] = %g is not finite.", i, x[i]);
    setContinuousStates(comp, x);
    comp->s.isDirtyValues = true;
    return OK;
}

Status commonGetContinuousStates(ModelInstance *comp, double x[], size_t nx) {
    if (nx != NX) return logError(comp, "GetContinuousStates: nx = %zu, but the model has %d states.", nx, NX);
    if (NX > 0 && !x) return logError(comp, "GetContinuousStates: x is NULL.");
    getContinuousStates(comp, x);
    return OK;
}

Status commonGetDerivatives(ModelInstance *comp, double dx[], size_t nx) {
    if (nx != NX) return logError(comp, "GetDerivatives: nx = %zu, but the model has %d states.", nx, NX);
    if (NX > 0 && !dx) return logError(comp, "GetDerivatives: derivatives is NULL.");
    Status st = getDerivatives(comp, dx);
    if (st > Warning) return st;
    for (size_t i = 0; i < nx; ++i)
        if (!isfinite(dx[i]))
            return logError(comp, "GetDerivatives: derivative %zu = %g is not finite at t = %g.", i, dx[i],
                            comp->s.time);
    return st;
}

Status commonGetEventIndicators(ModelInstance *comp, double z[], size_t nz) {
    if (nz != NZ)
        return logError(comp, "GetEventIndicators: ni = %zu, but the model has %d event indicators.", nz, NZ);
    if (NZ > 0 && !z) return logError(comp, "GetEventIndicators: eventIndicators is NULL.");
    Status st = getEventIndicators(comp, z);
    if (st > Warning) return st;
    for (size_t i = 0; i < nz; ++i)
        if (!isfinite(z[i]))
            return logError(comp, "GetEventIndicators: indicator %zu = %g is not finite at t = %g.", i, z[i],
                            comp->s.time);
    return st;
}

Status commonDirectionalDerivative(ModelInstance *comp, const uint32_t unknowns[], size_t nU,
                                   const uint32_t knowns[], size_t nK, const double seed[],
                                   double sensitivity[]) {
    if ((nU && (!unknowns || !sensitivity)) || (nK && (!knowns || !seed)))
        return logError(comp, "GetDirectionalDerivative: NULL array argument.");
    for (size_t i = 0; i < nU; ++i)
        if (checkVrType(comp, "GetDirectionalDerivative (unknown)", unknowns[i], TYPE_REAL) != OK) return Error;
    for (size_t i = 0; i < nK; ++i) {
        if (checkVrType(comp, "GetDirectionalDerivative (known)", knowns[i], TYPE_REAL) != OK) return Error;
        if (!isfinite(seed[i]))
            return logError(comp, "GetDirectionalDerivative: seed[%zu] = %g is not finite.", i, seed[i]);
    }
    if (comp->s.isDirtyValues) {
        Status st = calculateChecked(comp, "GetDirectionalDerivative");
        if (st > Warning) return st;
        comp->s.isDirtyValues = false;
    }
    return directionalDerivative(comp, unknowns, nU, knowns, nK, seed, sensitivity);
}

/* ---- FMU state ------------------------------------------------------------------------ */

Snapshot *getSnapshot(ModelInstance *comp) {
    Snapshot *snap = malloc(sizeof(Snapshot));
    if (!snap) {
        logError(comp, "GetFMUState: out of memory.");
        return NULL;
    }
    snap->magic = SNAPSHOT_MAGIC;
    snap->size = (uint32_t)sizeof(Snapshot);
    snap->s = comp->s;
    return snap;
}

Status setSnapshot(ModelInstance *comp, const Snapshot *snap) {
    if (!snap) return logError(comp, "SetFMUState: FMUState is NULL.");
    if (snap->magic != SNAPSHOT_MAGIC || snap->size != sizeof(Snapshot))
        return logError(comp, "SetFMUState: not an FMU state of this model.");
    comp->s = snap->s;
    return OK;
}

Status deserializeSnapshot(ModelInstance *comp, const char *bytes, size_t size, Snapshot **out) {
    if (!bytes || !out) return logError(comp, "DeSerializeFMUState: NULL argument.");
    if (size != sizeof(Snapshot))
        return logError(comp, "DeSerializeFMUState: size = %zu, a state of this model has %zu bytes.", size,
                        sizeof(Snapshot));
    Snapshot tmp;
    memcpy(&tmp, bytes, sizeof(Snapshot));
    if (tmp.magic != SNAPSHOT_MAGIC || tmp.size != sizeof(Snapshot))
        return logError(comp, "DeSerializeFMUState: the bytes are not a serialized state of this model.");
    if (!(tmp.s.state & (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode |
                         Terminated)))
        return logError(comp, "DeSerializeFMUState: corrupt state.");
    Snapshot *snap = malloc(sizeof(Snapshot)); /* *out is output only: never reuse it */
    if (!snap) return logError(comp, "DeSerializeFMUState: out of memory.");
    *snap = tmp;
    *out = snap;
    return OK;
}
