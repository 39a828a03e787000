/* FMI 2.0 front-end (Co-Simulation and Model Exchange): FMI 2 types in, one call into
 * ftc_instance out.
 * Every rule (call sequence, causality, lazy outputs, FMU states) lives in
 * ftc_instance.c so that the FMI 2 and FMI 3 binaries of a component behave alike. */
#include <limits.h>
#include <string.h>

#include "fmi2Functions.h"
#include "ftc_instance.h"

#define REAL_TYPES FTC_TYPE_BIT(FTC_REAL)
/* FMI 2 reads and writes enumerations through the Integer functions */
#define INTEGER_TYPES (FTC_TYPE_BIT(FTC_INTEGER) | FTC_TYPE_BIT(FTC_ENUMERATION))
#define BOOLEAN_TYPES FTC_TYPE_BIT(FTC_BOOLEAN)
#define NO_TYPES 0u  /* the model has no String variables */

static fmi2Status status_of(FtcStatus s) {
    switch (s) {
    case FTC_OK: return fmi2OK;
    case FTC_WARNING: return fmi2Warning;
    case FTC_DISCARD: return fmi2Discard;
    default: return fmi2Error;
    }
}

/* The FMI 2 logger is printf-like: pass the finished text through "%s" so a '%' in a
 * variable name or message is never read as a conversion. */
static void sink(const FtcHost *host, FtcStatus s, const char *category, const char *message) {
    fmi2CallbackLogger logger = (fmi2CallbackLogger)host->callback;
    if (logger != NULL)
        logger(host->env, host->instance_name, status_of(s), category, "%s", message);
}

static const char *identifier(void) {
    return ftc_model.identifier != NULL ? ftc_model.identifier : "FMU";
}

static fmi2Status unsupported(fmi2Component c, const char *fn, const char *why) {
    return status_of(ftc_error(c, "%s: not supported by %s (%s)", fn, identifier(), why));
}

/* ---- common functions ------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    return status_of(ftc_set_debug_logging(c, "fmi2SetDebugLogging", loggingOn != fmi2False,
                                           nCategories, categories));
}

static FtcHost host_of(fmi2String instanceName, const fmi2CallbackFunctions *functions) {
    FtcHost host = {NULL, NULL, NULL, NULL};
    /* the importer owns *functions: keep copies, not the pointer */
    if (functions != NULL && functions->logger != NULL) {
        host.sink = sink;
        host.callback = (void (*)(void))functions->logger;
        host.env = functions->componentEnvironment;
    }
    host.instance_name = instanceName != NULL ? instanceName : "";
    return host;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    FtcHost host = host_of(instanceName, functions);
    (void)fmuResourceLocation;  /* the models need no resources */
    (void)visible;
    if (fmuType != fmi2CoSimulation && !(fmuType == fmi2ModelExchange && ftc_model.me)) {
        ftc_host_log(&host, FTC_ERROR, "fmi2Instantiate: %s has no interface of fmuType = "
                     "%d", identifier(), (int)fmuType);
        return NULL;
    }
    if (fmuGUID == NULL || ftc_model.token == NULL || strcmp(fmuGUID, ftc_model.token) != 0) {
        ftc_host_log(&host, FTC_ERROR, "fmi2Instantiate: GUID \"%s\" does not match %s's "
                     "\"%s\" (modelDescription.xml and binary from different builds?)",
                     fmuGUID != NULL ? fmuGUID : "(null)", identifier(),
                     ftc_model.token != NULL ? ftc_model.token : "(null)");
        return NULL;
    }
    return ftc_instance_new(&ftc_model, instanceName, loggingOn != fmi2False, &host,
                            FTC_VRS_ROWS, fmuType == fmi2ModelExchange ? FTC_MODEL_EXCHANGE
                                                                      : FTC_CO_SIMULATION);
}

void fmi2FreeInstance(fmi2Component c) { ftc_instance_free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;  /* fixed-step models: no error control to tune */
    (void)tolerance;
    return status_of(ftc_set_start_time(c, "fmi2SetupExperiment", startTime,
                                        stopTimeDefined != fmi2False, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return status_of(ftc_enter_init(c, "fmi2EnterInitializationMode"));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return status_of(ftc_exit_init(c, "fmi2ExitInitializationMode"));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    return status_of(ftc_terminate(c, "fmi2Terminate"));
}

fmi2Status fmi2Reset(fmi2Component c) { return status_of(ftc_reset(c, "fmi2Reset")); }

/* ---- values ------------------------------------------------------------------------ */

/* Checks every reference before any value moves, so a failed call changes nothing. */
static fmi2Status check_all(fmi2Component c, const char *fn, const fmi2ValueReference vr[],
                            size_t nvr, const void *values, unsigned types,
                            const char *type_name, FtcAccess access) {
    if (c == NULL) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || values == NULL)
        return status_of(ftc_error(c, "%s: NULL array for %zu value reference(s)", fn, nvr));
    for (size_t i = 0; i < nvr; i++)
        if (ftc_check_access(c, fn, vr[i], types, type_name, access) != FTC_OK)
            return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    fmi2Status st = check_all(c, "fmi2GetReal", vr, nvr, value, REAL_TYPES, "Real", FTC_GET);
    for (size_t i = 0; st == fmi2OK && i < nvr; i++) value[i] = ftc_get_value(c, vr[i]);
    return st;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    fmi2Status st = check_all(c, "fmi2GetInteger", vr, nvr, value, INTEGER_TYPES, "Integer",
                              FTC_GET);
    for (size_t i = 0; st == fmi2OK && i < nvr; i++)
        value[i] = (fmi2Integer)ftc_to_integer(ftc_get_value(c, vr[i]), INT_MIN, INT_MAX);
    return st;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    fmi2Status st = check_all(c, "fmi2GetBoolean", vr, nvr, value, BOOLEAN_TYPES, "Boolean",
                              FTC_GET);
    for (size_t i = 0; st == fmi2OK && i < nvr; i++)
        value[i] = ftc_get_value(c, vr[i]) != 0.0 ? fmi2True : fmi2False;
    return st;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    return check_all(c, "fmi2GetString", vr, nvr, value, NO_TYPES, "String", FTC_GET);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    fmi2Status st = check_all(c, "fmi2SetReal", vr, nvr, value, REAL_TYPES, "Real", FTC_SET);
    for (size_t i = 0; st == fmi2OK && i < nvr; i++) ftc_set_value(c, vr[i], value[i]);
    return st;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    fmi2Status st = check_all(c, "fmi2SetInteger", vr, nvr, value, INTEGER_TYPES, "Integer",
                              FTC_SET);
    for (size_t i = 0; st == fmi2OK && i < nvr; i++) ftc_set_value(c, vr[i], value[i]);
    return st;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    fmi2Status st = check_all(c, "fmi2SetBoolean", vr, nvr, value, BOOLEAN_TYPES, "Boolean",
                              FTC_SET);
    for (size_t i = 0; st == fmi2OK && i < nvr; i++)
        ftc_set_value(c, vr[i], value[i] != fmi2False ? 1.0 : 0.0);
    return st;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    return check_all(c, "fmi2SetString", vr, nvr, value, NO_TYPES, "String", FTC_SET);
}

/* ---- FMU states -------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    FtcSnapshot *snap;
    FtcStatus st;
    if (c == NULL) return fmi2Error;
    if (FMUstate == NULL) return status_of(ftc_error(c, "fmi2GetFMUstate: FMUstate is NULL"));
    snap = *FMUstate;
    st = ftc_state_get(c, "fmi2GetFMUstate", &snap);
    if (st == FTC_OK) *FMUstate = snap;
    return status_of(st);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    return status_of(ftc_state_set(c, "fmi2SetFMUstate", FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    FtcSnapshot *snap;
    FtcStatus st;
    if (c == NULL) return fmi2Error;
    if (FMUstate == NULL) return status_of(ftc_error(c, "fmi2FreeFMUstate: FMUstate is NULL"));
    snap = *FMUstate;
    st = ftc_state_free(c, "fmi2FreeFMUstate", &snap);
    if (st == FTC_OK) *FMUstate = NULL;
    return status_of(st);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    return status_of(ftc_state_size(c, "fmi2SerializedFMUstateSize", FMUstate, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    return status_of(ftc_state_serialize(c, "fmi2SerializeFMUstate", FMUstate,
                                         (unsigned char *)serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    FtcSnapshot *snap = NULL;
    FtcStatus st;
    if (c == NULL) return fmi2Error;
    if (FMUstate == NULL)
        return status_of(ftc_error(c, "fmi2DeSerializeFMUstate: FMUstate is NULL"));
    st = ftc_state_deserialize(c, "fmi2DeSerializeFMUstate",
                               (const unsigned char *)serializedState, size, &snap);
    if (st == FTC_OK) *FMUstate = snap;
    return status_of(st);
}

/* ---- derivatives and step ---------------------------------------------------------- */

fmi2Status fmi2GetDirectionalDerivative(
    fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
    const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
    fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative",
                       "providesDirectionalDerivative = false");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs = false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder = 0");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;  /* snapshots are independent of the past */
    return status_of(ftc_do_step(c, "fmi2DoStep", currentCommunicationPoint,
                                 communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return unsupported(c, "fmi2CancelStep", "steps are never asynchronous");
}

/* ---- status inquiry ---------------------------------------------------------------
 * Steps complete synchronously, so the asynchronous kinds are never available: the
 * standard's answer for that is fmi2Discard. */

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    if (c == NULL) return fmi2Error;
    if (value == NULL) return status_of(ftc_error(c, "fmi2GetStatus: value is NULL"));
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (c == NULL) return fmi2Error;
    if (value == NULL) return status_of(ftc_error(c, "fmi2GetRealStatus: value is NULL"));
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = ftc_time(c);
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    if (c == NULL) return fmi2Error;
    if (value == NULL) return status_of(ftc_error(c, "fmi2GetIntegerStatus: value is NULL"));
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (c == NULL) return fmi2Error;
    if (value == NULL) return status_of(ftc_error(c, "fmi2GetBooleanStatus: value is NULL"));
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False;  /* a discarded step never means the model wants to stop */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    if (c == NULL) return fmi2Error;
    if (value == NULL) return status_of(ftc_error(c, "fmi2GetStringStatus: value is NULL"));
    return fmi2Discard;
}

/* ---- Model Exchange ---------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return status_of(ftc_enter_event_mode(c, "fmi2EnterEventMode"));
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *fmi2eventInfo) {
    FtcEvent ev;
    FtcStatus st;
    if (c == NULL) return fmi2Error;
    if (fmi2eventInfo == NULL)
        return status_of(ftc_error(c, "fmi2NewDiscreteStates: fmi2eventInfo is NULL"));
    st = ftc_update_discrete(c, "fmi2NewDiscreteStates", &ev);
    if (st > FTC_WARNING) return status_of(st);
    fmi2eventInfo->newDiscreteStatesNeeded = fmi2False;  /* one pass settles every model */
    fmi2eventInfo->terminateSimulation = fmi2False;
    fmi2eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    fmi2eventInfo->valuesOfContinuousStatesChanged = ev.states_changed ? fmi2True : fmi2False;
    fmi2eventInfo->nextEventTimeDefined = ev.next_defined ? fmi2True : fmi2False;
    fmi2eventInfo->nextEventTime = ev.next_defined ? ev.next_time : 0.0;
    return status_of(st);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return status_of(ftc_enter_continuous(c, "fmi2EnterContinuousTimeMode"));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    FtcStatus st;
    (void)noSetFMUStatePriorToCurrentPoint;  /* snapshots are independent of the past */
    if (c == NULL) return fmi2Error;
    st = ftc_completed_step(c, "fmi2CompletedIntegratorStep");
    if (enterEventMode != NULL) *enterEventMode = fmi2False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi2False;
    return status_of(st);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    return status_of(ftc_set_time(c, "fmi2SetTime", time));
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    return status_of(ftc_set_states(c, "fmi2SetContinuousStates", x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    return status_of(ftc_get_derivatives(c, "fmi2GetDerivatives", derivatives, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    return status_of(ftc_get_indicators(c, "fmi2GetEventIndicators", eventIndicators, ni));
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return status_of(ftc_get_states(c, "fmi2GetContinuousStates", x, nx));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[],
                                             size_t nx) {
    return status_of(ftc_get_nominals(c, "fmi2GetNominalsOfContinuousStates", x_nominal, nx));
}
